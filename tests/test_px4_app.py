"""Static checks of the PX4 external module tree (px4_app/, PX4 v1.14), a host syntax check of the
C++ glue against stub PX4 headers, and a build of the generated C with PX4's warning flags."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from quadgen.codegen.autopilot_c import gain_box
from quadgen.codegen.px4_module import HEADER, YAML
from quadgen.codegen.px4_module_params import MAX_NAME, MODULE_NAME, param_names
from quadgen.deploy.px4_params import CONTROLLER_PARAMS, gain_param, px4_values
from quadgen.model import layout
from quadgen.model.params import DEPLOYED, load_controller

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "px4_app"
MODULE = APP / "src" / "modules" / "quadgen_rl"
GLUE = (MODULE / "QuadgenRl.hpp", MODULE / "QuadgenRl.cpp")
#: The module's PX4 parameter definitions (MODULE_CONFIG) and the table of the fields they fill, both
#: generated from quadgen.codegen.px4_module_params.
MODULE_YAML = ROOT / "generated" / YAML
PARAMS_HEADER = ROOT / "generated" / HEADER
#: Include roots of PX4 headers (src/, src/lib, src/include of PX4-Autopilot and the build's uORB).
PX4_INCLUDE_ROOTS = ("drivers/", "lib/", "px4_platform_common/", "uORB/", "mathlib/", "matrix/", "systemlib/")
#: PX4's own parameters the module reads (mc_pos_control's limits, commander's spool-up time).
PX4_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TILTMAX_AIR", "MPC_TILTMAX_LND",
              "MPC_TKO_RAMP_T", "COM_SPOOLUP_TIME")
STD_HEADERS = {"stdlib.h", "string.h", "stdint.h", "math.h", "stdio.h", "float.h"}
#: Warning flags of PX4 v1.14 (cmake/px4_add_common_flags.cmake), C and C++.
PX4_WARNINGS = ("-Wall", "-Wextra", "-Werror", "-Warray-bounds", "-Wcast-align", "-Wdisabled-optimization",
                "-Wdouble-promotion", "-Wfatal-errors", "-Wfloat-equal", "-Wformat-security", "-Winit-self",
                "-Wlogical-op", "-Wpointer-arith", "-Wshadow", "-Wuninitialized", "-Wunknown-pragmas",
                "-Wunused-variable", "-Wno-missing-field-initializers", "-Wno-unused-parameter")
PX4_C_ONLY = ("-fno-common", "-Wbad-function-cast", "-Wnested-externs", "-Wstrict-prototypes")
PX4_CXX_ONLY = ("-fno-exceptions", "-fno-rtti", "-fno-threadsafe-statics", "-Wreorder")
PX4_OPT = ("-fdata-sections", "-ffunction-sections", "-funsafe-math-optimizations", "-fno-strict-aliasing",
           "-fno-math-errno")


def _yaml(path: Path) -> dict:
    try:
        import yaml
    except ModuleNotFoundError:
        return _mini_yaml(path.read_text())
    return yaml.safe_load(path.read_text())


def _mini_yaml(text: str) -> dict:
    """Just enough of module.yaml without PyYAML: {"parameters": [{"definitions": {NAME: {key: value}}}]}."""
    defs: dict[str, dict[str, str]] = {}
    current = None
    for line in text.splitlines():
        m = re.match(r"^      ([A-Z0-9_]+):\s*$", line)
        if m:
            current = defs.setdefault(m.group(1), {})
            continue
        m = re.match(r"^        (type|default|min|max):\s*(.+)$", line)
        if m and current is not None:
            current[m.group(1)] = m.group(2).strip()
    return {"module_name": re.search(r"^module_name:\s*(\S+)", text, re.M).group(1),
            "parameters": [{"definitions": defs}]}


def _definitions() -> dict[str, dict]:
    data = _yaml(MODULE_YAML)
    defs: dict[str, dict] = {}
    for group in data["parameters"]:
        defs.update(group["definitions"])
    return defs


def test_tree_layout():
    for rel in ("CMakeLists.txt", "src/CMakeLists.txt", "src/modules/quadgen_rl/CMakeLists.txt",
                "src/modules/quadgen_rl/QuadgenRl.hpp", "src/modules/quadgen_rl/QuadgenRl.cpp", "init/extras.txt",
                "README.md"):
        assert (APP / rel).is_file(), rel
    # The parameter definitions are generated (generated/px4/module.yaml), never kept by hand here.
    assert not list(APP.rglob("*.yaml")) and MODULE_YAML.is_file() and PARAMS_HEADER.is_file()
    src = (APP / "src" / "CMakeLists.txt").read_text()
    assert re.search(r"set\(config_module_list_external\s+modules/quadgen_rl\s+PARENT_SCOPE", src)
    assert "add_subdirectory(src)" in (APP / "CMakeLists.txt").read_text()


def test_module_cmake():
    text = (MODULE / "CMakeLists.txt").read_text()
    body = re.search(r"px4_add_module\((.*?)\n\s*\)", text, re.S).group(1)
    words = body.split()
    assert words[words.index("MODULE") + 1] == "modules__quadgen_rl"
    assert words[words.index("MAIN") + 1] == "quadgen_rl"
    assert "EXTERNAL" in words and words[words.index("MODULE_CONFIG") + 1] == "${QUADGEN_MODULE_CONFIG}"
    # PX4 prepends the module's folder to a MODULE_CONFIG entry: the generated file's path relative to it.
    assert "file(RELATIVE_PATH QUADGEN_MODULE_CONFIG ${CMAKE_CURRENT_SOURCE_DIR} ${QUADGEN_MODULE_YAML})" in text
    for path in ("${QUADGEN_GENERATED_DIR}/../px4/module.yaml", "${QUADGEN_GENERATED_DIR}/quadgen_px4_params.h"):
        assert path in text, path
    # PX4 adds external modules before platforms/, where the px4_work_queue target is defined: a
    # DEPENDS on it fails configuration for every board (the library is linked anyway).
    assert "px4_work_queue" not in words and "DEPENDS" not in words
    assert "QuadgenRl.cpp" in words and "${QUADGEN_C_SOURCES}" in words
    for name in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c", "quadgen_modes.c"):
        assert f"${{QUADGEN_GENERATED_DIR}}/{name}" in text
    # The default location is the checkout's generated/c (four levels up), relative, never absolute.
    assert "${CMAKE_CURRENT_LIST_DIR}/../../../../generated/c" in text
    assert (MODULE / "../../../../generated/c").resolve() == (ROOT / "generated" / "c").resolve()


def test_module_yaml_parameters(params):
    data = _yaml(MODULE_YAML)
    assert data["module_name"] == MODULE_NAME == "quadgen_rl"
    defs = _definitions()
    for name in defs:
        assert len(name) <= MAX_NAME == 16 and re.fullmatch(r"[A-Z][A-Z0-9_]*", name), name
    gains = {gain_param(g): g for g in layout.GAINS}
    assert set(defs) == set(gains) | set(CONTROLLER_PARAMS) | {"QG_GAIN_A", "QG_ACTOR_EN", "QG_SP_TIMEOUT",
                                                               "QG_GUARD_EN"}
    values = px4_values(load_controller(DEPLOYED))      # the PX4 default is the deployable controller
    for pname in list(gains) + list(CONTROLLER_PARAMS):
        assert defs[pname]["type"] == "float"
        assert float(defs[pname]["default"]) == pytest.approx(values[pname]), pname
        assert float(defs[pname]["min"]) <= values[pname] <= float(defs[pname]["max"]), pname
    assert float(defs["QG_GAIN_A"]["default"]) == pytest.approx(params.agent.gain_law_a)
    # The shipped agent was trained around the paper's gains: off by default on the deployable ones.
    assert defs["QG_ACTOR_EN"]["type"] == "boolean" and int(defs["QG_ACTOR_EN"]["default"]) == 0


def test_module_yaml_gain_ranges_are_the_generated_config_check_box():
    """PX4 accepts a QG_* gain only inside the box the generated config_check holds the manual gains
    to (quadgen/model/plausibility.py, rendered by autopilot_c.gain_box): no value QGC lets a user
    set is refused by the module at start or at a parameter update."""
    defs = _definitions()
    for name, lo, hi in gain_box():
        d = defs[gain_param(name)]
        assert float(d["min"]) == pytest.approx(float(lo.rstrip("f"))), name
        assert float(d["max"]) == pytest.approx(float(hi.rstrip("f"))), name


def test_glue_reads_every_parameter_through_the_generated_table():
    """The glue reads quadgen's parameters in one loop over the generated table (quadgen_px4_params.h),
    their handles from PX4's parameter enum through the table's names (QUADGEN_PX4_PARAM_NAMES); PX4's
    own (PX4_PARAMS) stay DEFINE_PARAMETERS; no QG_* name is written in the glue."""
    hpp, cpp = (p.read_text() for p in GLUE)
    assert '#include "quadgen_px4_params.h"' in hpp and "quadgen_px4_module_params_t _own" in hpp
    assert "constexpr px4::params QUADGEN_PARAMS[] = {QUADGEN_PX4_PARAM_NAMES(QUADGEN_PX4_ENUM)};" in cpp
    assert cpp.count("param_get(param_handle(QUADGEN_PARAMS[i]), ") == 2        # float, and int32 / boolean
    for kind in ("QUADGEN_PX4_TYPE_FLOAT", "QUADGEN_PX4_TYPE_BOOLEAN", "QUADGEN_PX4_TARGET_CONFIG"):
        assert kind in cpp, kind
    assert "read_quadgen_params(cfg);" in cpp and "QUADGEN_PX4_PARAMS[i].name" not in cpp
    assert "px4::params::QG_" not in hpp + cpp and "_param_qg_" not in hpp + cpp
    for name in PX4_PARAMS:
        assert f"px4::params::{name}>" in hpp, name


def test_glue_includes_only_generated_and_px4_headers():
    for path in GLUE:
        for inc in re.findall(r'^\s*#\s*include\s*[<"]([^>"]+)[>"]', path.read_text(), re.M):
            ok = (inc.startswith("quadgen_") or inc == "QuadgenRl.hpp" or inc in STD_HEADERS
                  or inc.startswith(PX4_INCLUDE_ROOTS))
            assert ok, f"{path.name} includes {inc}"


def test_glue_wiring():
    hpp, cpp = (p.read_text() for p in GLUE)
    assert "public ModuleBase<QuadgenRl>, public ModuleParams, public px4::ScheduledWorkItem" in hpp
    assert "px4::wq_configurations::rate_ctrl" in cpp
    assert "uORB::SubscriptionCallbackWorkItem _vehicle_angular_velocity_sub{this, ORB_ID(vehicle_angular_velocity)}" \
        in hpp
    for topic in ("vehicle_attitude", "vehicle_local_position", "trajectory_setpoint"):
        assert f"ORB_ID({topic})" in hpp
    assert "uORB::Publication<actuator_motors_s> _actuator_motors_pub{ORB_ID(actuator_motors)}" in hpp
    assert "matrix::Eulerf euler{matrix::Quatf{_attitude.q}}" in cpp
    # The actor runs in its own work item, on the generated schedule, through the split autopilot API.
    assert "class QuadgenRlAgent : public px4::ScheduledWorkItem" in hpp
    for fn in ("quadgen_autopilot_agent_due", "quadgen_autopilot_observation", "quadgen_autopilot_tune",
               "quadgen_autopilot_hold", "quadgen_autopilot_control", "quadgen_autopilot_motor_commands",
               "quadgen_autopilot_guard", "quadgen_autopilot_config_check"):
        assert fn + "(" in cpp, fn
    assert '"bench"' in cpp and "quadgen_rl_main" in cpp


def test_extras_replaces_the_stock_chain():
    lines = [ln.strip() for ln in (APP / "init" / "extras.txt").read_text().splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    stops = {"mc_rate_control stop", "mc_att_control stop", "mc_pos_control stop", "control_allocator stop"}
    assert stops <= set(lines)
    assert lines[-1] == "quadgen_rl start"
    assert all(lines.index(s) < lines.index("quadgen_rl start") for s in stops)


def test_readme_build_commands():
    text = (APP / "README.md").read_text()
    assert "make px4_fmu-v3_default EXTERNAL_MODULES_LOCATION=" in text
    assert "v1.14" in text and ("make px4_sitl gz_x500" in text or "make px4_sitl jmavsim" in text)
    assert "quadgen_rl bench" in text
    for path in [*APP.rglob("*")]:
        if path.is_file():
            assert str(ROOT) not in path.read_text(), f"{path} names this machine's checkout"


# ------------------------------------------------------------------------------------ host builds

def _stub_arity(n: int) -> str:
    """The stub DEFINE_PARAMETERS for up to ``n`` parameters: pick QG_Pk by the argument count."""
    args = ", ".join(f"_{k}" for k in range(1, n + 1))
    picks = ", ".join(f"QG_P{k}" for k in range(n, 0, -1))
    return (f"#define QG_NTH({args}, N, ...) N\n"
            f"#define DEFINE_PARAMETERS(...) QG_NTH(__VA_ARGS__, {picks})(__VA_ARGS__)")


STUBS: dict[str, str] = {
    "drivers/drv_hrt.h": """#pragma once
#include <stdint.h>
typedef uint64_t hrt_abstime;
hrt_abstime hrt_absolute_time();
namespace time_literals {
constexpr hrt_abstime operator "" _s(unsigned long long v) { return hrt_abstime(v * 1000000ULL); }
constexpr hrt_abstime operator "" _ms(unsigned long long v) { return hrt_abstime(v * 1000ULL); }
constexpr hrt_abstime operator "" _us(unsigned long long v) { return hrt_abstime(v); }
}
""",
    "lib/matrix/matrix/math.hpp": """#pragma once
namespace matrix {
struct Eulerf;
struct Quatf {
	explicit Quatf(const float (&q)[4]) : w(q[0]) {}
	Quatf(const Eulerf &e);
	void copyTo(float (&dst)[4]) const { dst[0] = w; }
	float w;
};
struct Eulerf {
	explicit Eulerf(const Quatf &q) : _v{q.w, 0.f, 0.f} {}
	Eulerf(float phi, float theta, float psi) : _v{phi, theta, psi} {}
	float phi() const { return _v[0]; }
	float theta() const { return _v[1]; }
	float psi() const { return _v[2]; }
	float _v[3];
};
inline Quatf::Quatf(const Eulerf &e) : w(e.phi()) {}
inline float wrap_pi(float x) { return x; }
}
""",
    "lib/mathlib/mathlib.h": """#pragma once
namespace math {
template<typename T> T constrain(T v, T lo, T hi) { return v < lo ? lo : (v > hi ? hi : v); }
template<typename T> T max(T a, T b) { return a > b ? a : b; }
template<typename T> T min(T a, T b) { return a < b ? a : b; }
template<typename T> T radians(T deg) { return deg * T(0.017453292519943295); }
}
""",
    "lib/perf/perf_counter.h": """#pragma once
enum perf_counter_type { PC_COUNT, PC_ELAPSED, PC_INTERVAL };
typedef struct perf_ctr_header *perf_counter_t;
perf_counter_t perf_alloc(enum perf_counter_type type, const char *name);
void perf_free(perf_counter_t);
void perf_begin(perf_counter_t);
void perf_end(perf_counter_t);
void perf_count(perf_counter_t);
void perf_print_counter(perf_counter_t);
""",
    "px4_platform_common/atomic.h": """#pragma once
namespace px4 {
template<typename T> class atomic {
public:
	explicit atomic(T v) : _v(v) {}
	T load() const { return _v; }
	void store(T v) { _v = v; }
private:
	T _v;
};
}
""",
    "px4_platform_common/defines.h": """#pragma once
#include <math.h>
#define PX4_OK 0
#define PX4_ERROR (-1)
#define __EXPORT __attribute__((visibility("default")))
#define PX4_ISFINITE(x) std::isfinite(x)
#include <cmath>
""",
    "px4_platform_common/posix.h": """#pragma once
int px4_usleep(unsigned usec);
""",
    "systemlib/mavlink_log.h": """#pragma once
#include <uORB/uORB.h>
#define mavlink_log_critical(pub, ...) do { (void)(pub); } while (0)
""",
    "px4_platform_common/log.h": """#pragma once
#include <stdio.h>
#define PX4_INFO(...) printf(__VA_ARGS__)
#define PX4_WARN(...) printf(__VA_ARGS__)
#define PX4_ERR(...) printf(__VA_ARGS__)
""",
    "px4_platform_common/getopt.h": """#pragma once
int px4_getopt(int argc, char *argv[], const char *options, int *myoptind, const char **myoptarg);
""",
    "px4_platform_common/module.h": """#pragma once
#include <px4_platform_common/atomic.h>
#include <px4_platform_common/log.h>
#define task_id_is_work_queue (-2)
#define PRINT_MODULE_DESCRIPTION(d) (void)(d)
#define PRINT_MODULE_USAGE_NAME(a, b) (void)(a)
#define PRINT_MODULE_USAGE_COMMAND(a) (void)(a)
#define PRINT_MODULE_USAGE_COMMAND_DESCR(a, b) (void)(a)
#define PRINT_MODULE_USAGE_PARAM_INT(c, d, lo, hi, t, o) (void)(t)
#define PRINT_MODULE_USAGE_DEFAULT_COMMANDS() (void)0
template<class T> class ModuleBase {
public:
	virtual ~ModuleBase() = default;
	static int main(int argc, char *argv[]) { return T::custom_command(argc - 1, argv + 1); }
	virtual int print_status() { return 0; }
	bool should_exit() const { return false; }
	void exit_and_cleanup() {}
	void request_stop() {}
protected:
	static px4::atomic<T *> _object;
	static int _task_id;
};
template<class T> px4::atomic<T *> ModuleBase<T>::_object{nullptr};
template<class T> int ModuleBase<T>::_task_id = -1;
""",
    "px4_platform_common/module_params.h": """#pragma once
#include <stdint.h>
#include "qg_params.h"
class ModuleParams {
public:
	explicit ModuleParams(ModuleParams *parent) {}
	virtual ~ModuleParams() = default;
	void updateParams() {}
};
typedef uint16_t param_t;
#define PARAM_INVALID ((uint16_t)0xffff)
param_t param_find(const char *name);
int param_get(param_t param, void *val);
inline static param_t param_handle(px4::params p) { return (param_t)p; }
template<px4::params P> struct ParamFloat { float get() const { return 0.f; } };
template<px4::params P> struct ParamBool { bool get() const { return true; } };
#define QG_EAT(...) __VA_ARGS__
#define QG_P1(a) QG_EAT a;
#define QG_P2(a, ...) QG_P1(a) QG_P1(__VA_ARGS__)
#define QG_P3(a, ...) QG_P1(a) QG_P2(__VA_ARGS__)
#define QG_P4(a, ...) QG_P1(a) QG_P3(__VA_ARGS__)
#define QG_P5(a, ...) QG_P1(a) QG_P4(__VA_ARGS__)
#define QG_P6(a, ...) QG_P1(a) QG_P5(__VA_ARGS__)
#define QG_P7(a, ...) QG_P1(a) QG_P6(__VA_ARGS__)
#define QG_P8(a, ...) QG_P1(a) QG_P7(__VA_ARGS__)
#define QG_P9(a, ...) QG_P1(a) QG_P8(__VA_ARGS__)
#define QG_P10(a, ...) QG_P1(a) QG_P9(__VA_ARGS__)
#define QG_P11(a, ...) QG_P1(a) QG_P10(__VA_ARGS__)
#define QG_P12(a, ...) QG_P1(a) QG_P11(__VA_ARGS__)
#define QG_P13(a, ...) QG_P1(a) QG_P12(__VA_ARGS__)
#define QG_P14(a, ...) QG_P1(a) QG_P13(__VA_ARGS__)
#define QG_P15(a, ...) QG_P1(a) QG_P14(__VA_ARGS__)
#define QG_P16(a, ...) QG_P1(a) QG_P15(__VA_ARGS__)
#define QG_P17(a, ...) QG_P1(a) QG_P16(__VA_ARGS__)
#define QG_P18(a, ...) QG_P1(a) QG_P17(__VA_ARGS__)
#define QG_P19(a, ...) QG_P1(a) QG_P18(__VA_ARGS__)
#define QG_P20(a, ...) QG_P1(a) QG_P19(__VA_ARGS__)
#define QG_P21(a, ...) QG_P1(a) QG_P20(__VA_ARGS__)
#define QG_P22(a, ...) QG_P1(a) QG_P21(__VA_ARGS__)
#define QG_P23(a, ...) QG_P1(a) QG_P22(__VA_ARGS__)
#define QG_P24(a, ...) QG_P1(a) QG_P23(__VA_ARGS__)
#define QG_P25(a, ...) QG_P1(a) QG_P24(__VA_ARGS__)
#define QG_P26(a, ...) QG_P1(a) QG_P25(__VA_ARGS__)
#define QG_P27(a, ...) QG_P1(a) QG_P26(__VA_ARGS__)
#define QG_P28(a, ...) QG_P1(a) QG_P27(__VA_ARGS__)
#define QG_P29(a, ...) QG_P1(a) QG_P28(__VA_ARGS__)
#define QG_P30(a, ...) QG_P1(a) QG_P29(__VA_ARGS__)
#define QG_P31(a, ...) QG_P1(a) QG_P30(__VA_ARGS__)
#define QG_P32(a, ...) QG_P1(a) QG_P31(__VA_ARGS__)
#define QG_P33(a, ...) QG_P1(a) QG_P32(__VA_ARGS__)
#define QG_P34(a, ...) QG_P1(a) QG_P33(__VA_ARGS__)
#define QG_P35(a, ...) QG_P1(a) QG_P34(__VA_ARGS__)
#define QG_P36(a, ...) QG_P1(a) QG_P35(__VA_ARGS__)
#define QG_P37(a, ...) QG_P1(a) QG_P36(__VA_ARGS__)
#define QG_P38(a, ...) QG_P1(a) QG_P37(__VA_ARGS__)
#define QG_P39(a, ...) QG_P1(a) QG_P38(__VA_ARGS__)
#define QG_P40(a, ...) QG_P1(a) QG_P39(__VA_ARGS__)
""" + _stub_arity(40) + """
""",
    "px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp": """#pragma once
#include <stdint.h>
namespace px4 {
struct wq_config_t { const char *name; };
namespace wq_configurations {
extern const wq_config_t rate_ctrl;
extern const wq_config_t nav_and_controllers;
extern const wq_config_t hp_default;
extern const wq_config_t lp_default;
}
class WorkItem {
public:
	WorkItem(const char *name, const wq_config_t &config) {}
	virtual ~WorkItem() = default;
	void ScheduleNow() {}
protected:
	virtual void Run() = 0;
};
class ScheduledWorkItem : public WorkItem {
public:
	ScheduledWorkItem(const char *name, const wq_config_t &config) : WorkItem(name, config) {}
	void ScheduleDelayed(uint32_t delay_us) {}
	void ScheduleOnInterval(uint32_t interval_us, uint32_t delay_us = 0) {}
	void ScheduleClear() {}
};
}
""",
    "uORB/uORB.h": """#pragma once
#include <stdint.h>
struct orb_metadata { const char *o_name; };
#define ORB_ID(name) (&__orb_##name)
#define ORB_DECLARE(name) extern const struct orb_metadata __orb_##name
typedef void *orb_advert_t;
""",
    "uORB/Subscription.hpp": """#pragma once
#include <uORB/uORB.h>
namespace uORB {
class Subscription {
public:
	explicit Subscription(const orb_metadata *meta, uint8_t instance = 0) {}
	bool updated() { return false; }
	bool update(void *dst) { return false; }
	bool copy(void *dst) { return false; }
};
class SubscriptionInterval {
public:
	SubscriptionInterval(const orb_metadata *meta, uint32_t interval_us = 0, uint8_t instance = 0) {}
	bool updated() { return false; }
	bool copy(void *dst) { return false; }
};
}
""",
    "uORB/SubscriptionCallback.hpp": """#pragma once
#include <uORB/Subscription.hpp>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
namespace uORB {
class SubscriptionCallbackWorkItem : public Subscription {
public:
	SubscriptionCallbackWorkItem(px4::WorkItem *work_item, const orb_metadata *meta, uint8_t instance = 0)
		: Subscription(meta, instance) {}
	bool registerCallback() { return true; }
	void unregisterCallback() {}
};
}
""",
    "uORB/Publication.hpp": """#pragma once
#include <uORB/uORB.h>
namespace uORB {
template<typename T> class Publication {
public:
	explicit Publication(const orb_metadata *meta) {}
	bool publish(const T &data) { return true; }
};
template<typename T> class PublicationData : public Publication<T> {
public:
	explicit PublicationData(const orb_metadata *meta) : Publication<T>(meta) {}
	T &get() { return _data; }
	bool update() { return this->publish(_data); }
	bool advertise() { return true; }
private:
	T _data{};
};
}
""",
    "uORB/topics/actuator_motors.h": """#pragma once
#include <uORB/uORB.h>
struct actuator_motors_s {
	uint64_t timestamp; uint64_t timestamp_sample; uint16_t reversible_flags;
	static constexpr uint8_t NUM_CONTROLS = 12;
	float control[12];
};
ORB_DECLARE(actuator_motors);
""",
    "uORB/topics/parameter_update.h": """#pragma once
#include <uORB/uORB.h>
struct parameter_update_s { uint64_t timestamp; uint32_t instance; };
ORB_DECLARE(parameter_update);
""",
    "uORB/topics/trajectory_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct trajectory_setpoint_s {
	uint64_t timestamp; float position[3]; float velocity[3]; float acceleration[3]; float jerk[3];
	float yaw; float yawspeed;
};
ORB_DECLARE(trajectory_setpoint);
""",
    "uORB/topics/vehicle_angular_velocity.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_angular_velocity_s { uint64_t timestamp; uint64_t timestamp_sample; float xyz[3];
	float xyz_derivative[3]; };
ORB_DECLARE(vehicle_angular_velocity);
""",
    "uORB/topics/vehicle_attitude.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_attitude_s { uint64_t timestamp; uint64_t timestamp_sample; float q[4]; float delta_q_reset[4];
	uint8_t quat_reset_counter; };
ORB_DECLARE(vehicle_attitude);
""",
    "uORB/topics/vehicle_control_mode.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_control_mode_s { uint64_t timestamp; bool flag_armed; bool flag_multicopter_position_control_enabled;
	bool flag_control_manual_enabled; bool flag_control_auto_enabled; bool flag_control_offboard_enabled;
	bool flag_control_rates_enabled; bool flag_control_attitude_enabled; bool flag_control_acceleration_enabled;
	bool flag_control_velocity_enabled; bool flag_control_position_enabled; bool flag_control_altitude_enabled;
	bool flag_control_climb_rate_enabled; bool flag_control_termination_enabled; };
ORB_DECLARE(vehicle_control_mode);
""",
    "uORB/topics/vehicle_local_position.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_local_position_s {
	uint64_t timestamp; uint64_t timestamp_sample; bool xy_valid; bool z_valid; bool v_xy_valid; bool v_z_valid;
	float x; float y; float z; float delta_xy[2]; uint8_t xy_reset_counter; float delta_z; uint8_t z_reset_counter;
	float vx; float vy; float vz; float z_deriv; float delta_vxy[2]; uint8_t vxy_reset_counter; float delta_vz;
	uint8_t vz_reset_counter; float heading; float delta_heading; uint8_t heading_reset_counter;
};
ORB_DECLARE(vehicle_local_position);
""",
    "uORB/topics/takeoff_status.h": """#pragma once
#include <uORB/uORB.h>
struct takeoff_status_s { uint64_t timestamp; uint8_t takeoff_state; float tilt_limit;
	static constexpr uint8_t TAKEOFF_STATE_UNINITIALIZED = 0; static constexpr uint8_t TAKEOFF_STATE_DISARMED = 1;
	static constexpr uint8_t TAKEOFF_STATE_SPOOLUP = 2; static constexpr uint8_t TAKEOFF_STATE_READY_FOR_TAKEOFF = 3;
	static constexpr uint8_t TAKEOFF_STATE_RAMPUP = 4; static constexpr uint8_t TAKEOFF_STATE_FLIGHT = 5; };
ORB_DECLARE(takeoff_status);
""",
    "uORB/topics/vehicle_attitude_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_attitude_setpoint_s { uint64_t timestamp; float roll_body; float pitch_body; float yaw_body;
	float yaw_sp_move_rate; float q_d[4]; float thrust_body[3]; bool reset_integral; bool fw_control_yaw_wheel; };
ORB_DECLARE(vehicle_attitude_setpoint);
""",
    "uORB/topics/vehicle_constraints.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_constraints_s { uint64_t timestamp; float speed_up; float speed_down; bool want_takeoff; };
ORB_DECLARE(vehicle_constraints);
""",
    "uORB/topics/vehicle_land_detected.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_land_detected_s { uint64_t timestamp; bool freefall; bool ground_contact; bool maybe_landed;
	bool landed; };
ORB_DECLARE(vehicle_land_detected);
""",
    "uORB/topics/vehicle_local_position_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_local_position_setpoint_s { uint64_t timestamp; float x; float y; float z; float vx; float vy;
	float vz; float acceleration[3]; float thrust[3]; float yaw; float yawspeed; };
ORB_DECLARE(vehicle_local_position_setpoint);
""",
    "uORB/topics/vehicle_rates_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_rates_setpoint_s { uint64_t timestamp; float roll; float pitch; float yaw; float thrust_body[3];
	bool reset_integral; };
ORB_DECLARE(vehicle_rates_setpoint);
""",
    "uORB/topics/vehicle_status.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_status_s { uint64_t timestamp; uint8_t arming_state; uint8_t nav_state; };
ORB_DECLARE(vehicle_status);
""",
    "uORB/topics/vehicle_thrust_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_thrust_setpoint_s { uint64_t timestamp; uint64_t timestamp_sample; float xyz[3]; };
ORB_DECLARE(vehicle_thrust_setpoint);
""",
    "uORB/topics/vehicle_torque_setpoint.h": """#pragma once
#include <uORB/uORB.h>
struct vehicle_torque_setpoint_s { uint64_t timestamp; uint64_t timestamp_sample; float xyz[3]; };
ORB_DECLARE(vehicle_torque_setpoint);
""",
}


@pytest.fixture(scope="module")
def generated_c(tmp_path_factory) -> Path:
    """generated/c as the module builds it: controller (make codegen), actor (quadgen export; here the
    fixed-seed random actor), autopilot, and the flight-mode unit (make codegen)."""
    from quadgen.deploy import actor_export as ax
    from quadgen.deploy import autopilot_export as apx

    d = tmp_path_factory.mktemp("generated_c")
    apx.stage_sources(d, ax.random_actor_arrays(0), actor_source="random actor (seed 0)")
    for name in ("quadgen_modes.h", "quadgen_modes.c", PARAMS_HEADER.name):
        shutil.copyfile(ROOT / "generated" / "c" / name, d / name)
    return d


@pytest.fixture(scope="module")
def stubs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("px4_stubs")
    for rel, text in STUBS.items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text(text)
    # px4::params, as PX4 generates it (px4_parameters.hpp: an enum class of every parameter of the
    # build): PX4's own parameters and the module's (generated/px4/module.yaml).
    names = [*PX4_PARAMS, *param_names()]
    (d / "px4_platform_common" / "qg_params.h").write_text(
        "#pragma once\n#include <stdint.h>\nnamespace px4 { enum class params : uint16_t { " + ", ".join(names)
        + " }; }\n")
    return d


def test_glue_compiles_against_stub_px4_headers(stubs, generated_c):
    if shutil.which("g++") is None:
        pytest.fail("host g++ not found (apt-get install g++)")
    cmd = ["g++", "-std=c++14", "-fsyntax-only", *PX4_WARNINGS, *PX4_CXX_ONLY, '-DMODULE_NAME="quadgen_rl"',
           f"-I{stubs}", f"-I{generated_c}", f"-I{MODULE}", str(MODULE / "QuadgenRl.cpp")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_generated_c_builds_with_px4_flags(generated_c, tmp_path):
    """PX4's own flags plus the module's per-file overrides (QUADGEN_C_FLAGS of its CMakeLists), for the
    generated C and the module's own C unit (quadgen_modes.c)."""
    text = (MODULE / "CMakeLists.txt").read_text()
    overrides = shlex.split(re.search(r'set\(QUADGEN_C_FLAGS "([^"]*)"\)', text).group(1))
    assert "-ffp-contract=off" in overrides and "-fno-unsafe-math-optimizations" in overrides
    sources = [generated_c / n for n in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c")]
    for src in [*sources, generated_c / "quadgen_modes.c"]:     # and the module's flight-mode unit
        name = src.name
        cmd = ["gcc", "-std=gnu11", "-O2", *PX4_OPT, *PX4_WARNINGS, *PX4_C_ONLY, *overrides, f"-I{generated_c}",
               "-c", str(src), "-o", str(tmp_path / (name + ".o"))]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, f"{name}: {proc.stderr}"
