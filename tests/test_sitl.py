"""Software in the loop: the compiled float flight C (controller + actor + autopilot) flying the Python
plant gives the same score as the Python-only evaluation with the same actor (quadgen.sim.engine.runner.fly
with the compressed actor the C computes, quadgen.codegen.actor_quant.policy), and `quadgen sitl`
reports it."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from quadgen.codegen.actor_quant import policy as compressed_policy
from quadgen.deploy import sitl, sitl_cli
from quadgen.rl.networks import Actor
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import FlightMetrics

#: Acceptance: SITL RMSE == Python-only RMSE within 1e-4 relative (same actor, nominal).
REL_TOL = 1e-4
#: Observation scaling of the test actor: positions ~10 m, angles ~0.3 rad, errors ~0.05 rad, so
#: that every input moves the random network and its actions reach +-0.3 (gains change +-12 %).
OBS_SCALE = np.array([0.2, 0.2, 0.5, 5, 5, 2, 1, 1, 1, 20, 20, 20])


@pytest.fixture(scope="module")
def actor() -> Iterator[Actor]:
    """A fixed-seed actor with PyTorch's default initialisation (no trained agent is needed)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one tiny inference per agent step: threads only cost time
    torch.manual_seed(0)
    yield Actor(np.zeros(12), OBS_SCALE, final_init=0.0).eval()
    torch.set_num_threads(threads)


def _policy(actor: Actor):
    """The actor as the flight C flies it: compressed (int8 weights, quadgen.codegen.actor_quant)."""
    return compressed_policy(actor.export_arrays(), observation="paper")


def _python_only(params, actor: Actor, scenario: str) -> FlightMetrics:
    log = fly(make_flight(params, scenario, "paper", 1, "c"), [0], policy=_policy(actor))
    return FlightMetrics.from_errors(log.agent_err[:, 0]), log


@pytest.fixture(scope="module")
def checkpoint(actor, tmp_path_factory) -> Path:
    from quadgen.rl.checkpoint import save_checkpoint

    path = tmp_path_factory.mktemp("sitl") / "agent.pt"
    save_checkpoint(path, {"agent": {"actor": actor.state_dict()}, "config": {}, "obs_dim": 12, "act_dim": 5})
    return path


def test_sitl_equals_python_only_nominal(params, actor):
    py, log = _python_only(params, actor, "nominal")
    res = sitl.run_sitl(actor.export_arrays(), params, scenario="nominal", observation="paper")
    rel = abs(res.rmse - py.rmse) / py.rmse
    print(f"\nSITL (float C autopilot) RMSE {res.rmse:.9e} vs Python-only {py.rmse:.9e} rad: "
          f"relative difference {rel:.2e} ({res.wall_s:.1f} s for 18,000 steps); bins {res.bin_counts}")
    assert rel <= REL_TOL
    assert res.bin_counts == list(py.bin_counts) and res.reward == py.reward_sum
    np.testing.assert_allclose(res.err_norm, log.agent_err[:, 0], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(res.gains, log.gains[:, 0], rtol=1e-4)
    assert np.abs(res.actions).max() > 0.1  # the actor really tunes
    assert res.status_counts.get("agent_step") == 900 and "actor_fallback" not in res.status_counts


def test_sitl_cli_json_with_motor_lag(params, actor, checkpoint, capsys):
    """`quadgen sitl CHECKPOINT --scenario motor_lag --json`: the motor lag of the scenario is in the
    loop (a different score from nominal) and still equals the Python-only evaluation."""
    assert sitl_cli.sitl_main([str(checkpoint), "--scenario", "motor_lag", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"rmse", "max_err", "bin_counts", "reward", "scenario"} <= set(report)
    assert report["scenario"] == "motor_lag" and len(report["bin_counts"]) == 6
    assert sum(report["bin_counts"]) == 900 and report["actor"].endswith("agent.pt")
    py, _ = _python_only(params, actor, "motor_lag")
    assert abs(report["rmse"] - py.rmse) / py.rmse <= REL_TOL
    assert report["reward"] == py.reward_sum


def test_sitl_cli_errors(tmp_path, capsys):
    assert sitl_cli.sitl_main([str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    assert sitl_cli.sitl_main(["--random-actor", "--scenario", "no_such_scenario"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
