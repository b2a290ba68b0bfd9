module_name: quadgen_rl
parameters:
  - group: quadgen RL gain tuning
    definitions:
      QG_KP1_Z:
        description:
          short: Altitude position gain k_P1,z
          long: Manual gain of the altitude law (eq 9), table 4 of the paper.
        type: float
        default: 1.2
        min: 0.89
        max: 89
        decimal: 3
        increment: 0.1
      QG_KP2_Z:
        description:
          short: Altitude velocity gain k_P2,z
          long: Manual gain of the altitude law (eq 9), table 4 of the paper.
        type: float
        default: 4.5
        min: 1.98
        max: 198
        decimal: 3
        increment: 0.1
      QG_KP1_XY:
        description:
          short: Horizontal position gain k_P1,xy
          long: Manual gain of the horizontal position law (eq 11), x and y alike.
        type: float
        default: 1.6
        min: 0.06
        max: 6
        decimal: 3
        increment: 0.01
      QG_KP2_XY:
        description:
          short: Horizontal velocity gain k_P2,xy
          long: Manual gain of the horizontal position law (eq 11), x and y alike.
        type: float
        default: 5.0
        min: 0.39
        max: 39
        decimal: 3
        increment: 0.01
      QG_KD_XY:
        description:
          short: Horizontal derivative gain k_D,xy
          long: Gain of the filtered derivative of the horizontal law (eq 11).
        type: float
        default: 0.3
        min: 0.029
        max: 2.9
        decimal: 4
        increment: 0.01
      QG_KP1_ATT:
        description:
          short: Roll/pitch angle gain k_P1,phi-theta
          long: Manual value; the actor rescales it online by (1 + a n) (eq 22).
        type: float
        default: 4.0
        min: 0.4
        max: 40
        decimal: 3
        increment: 0.01
      QG_KP1_PSI:
        description:
          short: Yaw angle gain k_P1,psi
          long: Manual value; the actor rescales it online by (1 + a n) (eq 22).
        type: float
        default: 1.2
        min: 0.2
        max: 20
        decimal: 3
        increment: 0.01
      QG_KP2_ATT:
        description:
          short: Roll/pitch rate gain k_P2,phi-theta
          long: Manual value; the actor rescales it online by (1 + a n) (eq 22).
        type: float
        default: 18.0
        min: 1.1467
        max: 114.67
        decimal: 3
        increment: 0.01
      QG_KP2_PSI:
        description:
          short: Yaw rate gain k_P2,psi
          long: Manual value; the actor rescales it online by (1 + a n) (eq 22).
        type: float
        default: 4.0
        min: 0.54801
        max: 54.801
        decimal: 4
        increment: 0.01
      QG_KD_ATT:
        description:
          short: Roll/pitch derivative gain k_D,phi-theta
          long: Manual value; the actor rescales it online by (1 + a n) (eq 22).
        type: float
        default: 1.5
        min: 0.081905
        max: 8.1905
        decimal: 5
        increment: 0.001
      QG_KI_Z:
        description:
          short: Vertical velocity integral gain k_I,z
          long: Integral action of the velocity loop (1/s), with anti-windup; 0 turns it off (the paper's controller).
        type: float
        default: 3.0
        min: 0
        max: 30
        decimal: 3
        increment: 0.01
      QG_KI_XY:
        description:
          short: Horizontal velocity integral gain k_I,xy
          long: Integral action of the velocity loop (1/s), with anti-windup; 0 turns it off (the paper's controller).
        type: float
        default: 1.0
        min: 0
        max: 10
        decimal: 3
        increment: 0.01
      QG_BRAKE_ACC:
        description:
          short: Braking deceleration of a position step
          long: The horizontal position term is limited to sqrt(2 a |e|) so that a long step arrives without overshoot (m/s^2).
        type: float
        default: 4.0
        min: 0.5
        max: 1000.0
        decimal: 2
        increment: 0.1
      QG_IMAX_XY:
        description:
          short: Anti-windup bound of the horizontal velocity integrators
          long: The integrators' acceleration stays within this (m/s^2).
        type: float
        default: 2.0
        min: 0.01
        max: 10.0
        decimal: 2
        increment: 0.1
      QG_IMAX_Z:
        description:
          short: Anti-windup bound of the vertical velocity integrator
          long: The integrator's acceleration stays within this (m/s^2); about g times the hover-thrust error it may absorb.
        type: float
        default: 5.0
        min: 0.01
        max: 10.0
        decimal: 2
        increment: 0.1
      QG_MASS:
        description:
          short: Vehicle mass told to the controller
          long: Total mass (kg) of eqs (1)-(2), for the hover thrust m g and the position loops' feed-forward.
        type: float
        default: 1.2
        min: 0.05
        max: 50.0
        decimal: 3
        increment: 0.01
      QG_ARM:
        description:
          short: Arm length told to the controller
          long: Centre to rotor (m) of the X frame's torque map, eq (5).
        type: float
        default: 0.225
        min: 0.02
        max: 2.0
        decimal: 3
        increment: 0.005
      QG_IXX:
        description:
          short: Roll inertia told to the controller
          long: Ixx (kg m^2) of the feedback linearisation, eq (13).
        type: float
        default: 0.0131
        min: 1e-05
        max: 5.0
        decimal: 5
        increment: 0.0001
      QG_IYY:
        description:
          short: Pitch inertia told to the controller
          long: Iyy (kg m^2) of the feedback linearisation, eq (13).
        type: float
        default: 0.0131
        min: 1e-05
        max: 5.0
        decimal: 5
        increment: 0.0001
      QG_IZZ:
        description:
          short: Yaw inertia told to the controller
          long: Izz (kg m^2) of the feedback linearisation, eq (13).
        type: float
        default: 0.0234
        min: 1e-05
        max: 10.0
        decimal: 5
        increment: 0.0001
      QG_TMAX:
        description:
          short: Maximum thrust of one motor told to the controller
          long: Thrust (N) at full command, the motor command being T / QG_TMAX (linear map).
        type: float
        default: 8.43
        min: 0.1
        max: 500.0
        decimal: 2
        increment: 0.01
      QG_CD_CL:
        description:
          short: Yaw torque per newton of thrust told to the controller
          long: cD/cL (m) of eq (5), the yaw torque per unit thrust difference.
        type: float
        default: 0.0237
        min: 0.0001
        max: 0.5
        decimal: 4
        increment: 0.0001
      QG_GAIN_A:
        description:
          short: Gain-law range a
          long: The tuned gains are k = k0 (1 + a n) with the actor's action n in [-1, 1] (eq 22). Values outside
            [0, 1) make the generated code fall back to the manual gains.
        type: float
        default: 0.4
        min: 0.0
        max: 0.99
        decimal: 2
        increment: 0.05
      QG_ACTOR_EN:
        description:
          short: Online gain tuning by the actor
          long: If disabled, the five tuned gains stay at their manual values (n = 0) and the status reports it. Off by default, since the shipped agent was trained around the paper's gains, not the deployable controller's (the QG_* defaults).
        type: boolean
        default: 0
      QG_GUARD_EN:
        description:
          short: Run-time guard of the agent
          long: If enabled, the agent's action fades to the manual gains while the observation is outside the
            agent's training envelope or the attitude loop is failing (mean attitude error above 20 degrees
            RMS, or the motors desaturating half of the time), and fades back in after (docs/guard.md).
        type: boolean
        default: 1
      QG_SP_TIMEOUT:
        description:
          short: Setpoint timeout
          long: In a mode with position control, a trajectory_setpoint older than this is not flown; quadgen
            holds the position and heading where the timeout began and reports it (a backstop behind the
            commander's own failsafes, e.g. COM_OF_LOSS_T for Offboard).
        type: float
        default: 1.0
        min: 0.1
        max: 10.0
        unit: s
        decimal: 1
        increment: 0.1
