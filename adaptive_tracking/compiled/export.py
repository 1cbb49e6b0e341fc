"""The controller step as dependency-free C99 for the user's own C/C++ loop (ros2_control,
libfranka, a microcontroller): `export_c(controller, directory)` writes

    PREFIX.c, PREFIX.h    CasADi's generated code of PREFIX_step and PREFIX_initial_state
                          (`step.build_step_functions`: the controller's own laws evaluated on
                          symbols), double precision, needing only <math.h> (libm)
    PREFIX_data.h         the exported controller's gains, initial estimates and period, the
                          work-array sizes, and one example measurement and reference
    example.c             a harness: reads one step's measurement and reference per line on
                          stdin and prints tau and the flags, or times the step (--time N)
    layout.json           every input and output: order, sizes, entry names, units
    README.md             the compile lines and the calling convention

The step's calling convention is CasADi's: `PREFIX_step(arg, res, iw, w, 0)` with
arg = {state, gains, q, dq, x, dx, reference, h} and res = {tau, state_next, rate, flags}
(pointers to double arrays, sizes in layout.json), iw and w work arrays of the sizes in
PREFIX_data.h; it returns 0. The state starts at PREFIX_initial_state(theta_k0, theta_d0,
gains); flags[0] = 1 where J_hat is singular (the Python step raises there), flags[1] = 1 where
tau or the rate is not finite: hold the last torque and stop in both cases.

Units: q rad (m for prismatic joints), dq rad/s, x m, dx m/s, x_d'' m/s^2, h s, tau N m (N).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.laws import gain_vector
from adaptive_tracking.compiled.step import (
    INITIAL_INPUTS,
    STEP_INPUTS,
    STEP_OUTPUTS,
    build_step_functions,
)
from adaptive_tracking.exceptions import CompiledBackendUnsupported, ParameterError

LAYOUT_FORMAT = "adaptive_tracking.export_c/1"
CODEGEN_OPTIONS = {"with_header": True, "casadi_real": "double", "casadi_int": "int"}
TASK_AXES = ("x", "y", "z")


def _gain_entries(controller) -> list[str]:
    """Names of the entries of `laws.gain_vector`, in its order."""
    resolved = controller.gains.resolve(controller.model)
    names = []
    for field in dataclasses.fields(resolved):
        size = np.asarray(getattr(resolved, field.name)).size
        names += [field.name] if size == 1 else [f"{field.name}[{i}]" for i in range(size)]
    if controller.posture is not None:
        size = np.size(controller.posture.q_rest)
        names += [f"q_rest[{i}]" for i in range(size)]
        k0 = max(1, np.size(controller.posture.k0))
        names += ["k0"] if k0 == 1 else [f"k0[{i}]" for i in range(k0)]
    return names


def _state_entries(controller) -> list[str]:
    """Names of the state's entries (ABTTC: theta_k_hat, mu, theta_d_hat, nu; AJAC: the
    estimates), each with the parameter it belongs to."""
    model = controller.model
    kinematic = list(getattr(model, "kinematic_parameter_names", [])) or [
        f"{i}" for i in range(controller.n_kinematic)]
    dynamic = list(getattr(model, "dynamic_parameter_names", [])) or [
        f"{i}" for i in range(controller.n_dynamic)]
    names = [""] * controller.initial_state().size
    for key, indices in controller.unpack(np.arange(len(names))).items():
        labels = kinematic if key in ("theta_k_hat", "mu") else dynamic
        for label, index in zip(labels, np.asarray(indices).tolist()):
            names[index] = f"{key}[{label}]"
    return names


def layout_of(controller, functions: dict[str, ca.Function], prefix: str,
              joint_names=None) -> dict:
    """The JSON description of the exported functions' inputs and outputs."""
    n, m = controller.n, controller.m
    joints = list(joint_names) if joint_names is not None else [f"joint{i}" for i in range(n)]
    rows = getattr(getattr(controller.model, "kinematic", None), "task_rows", range(m))
    axes = [TASK_AXES[int(r)] if int(r) < 3 else f"axis{int(r)}" for r in rows]
    state = _state_entries(controller)
    gains = _gain_entries(controller)
    described = {
        "state": (state, "the controller state (estimates in their parameters' units)"),
        "gains": (gains, "the resolved gains in laws.gain_vector order, then the null-space "
                         "posture's q_rest (rad, m) and k0"),
        "q": (joints, "rad (m for prismatic joints)"),
        "dq": (joints, "rad/s (m/s)"),
        "x": (axes, "m, measured task position"),
        "dx": (axes, "m/s"),
        "reference": ([f"x_d[{a}]" for a in axes] + [f"dx_d[{a}]" for a in axes]
                      + [f"ddx_d[{a}]" for a in axes], "m, m/s, m/s^2: x_d, x_d', x_d''"),
        "h": (["h"], "s, the controller period (state_next = state + h rate)"),
        "tau": (joints, "N m (N for prismatic joints), unsaturated"),
        "state_next": (state, "the state after this period (forward Euler)"),
        "rate": (state, "the state's time derivative, per s"),
        "flags": (["J_hat singular", "tau or rate not finite"], "1.0 where true, else 0.0"),
        "theta_k0": (state[:controller.n_kinematic], "initial kinematic estimates"),
        "theta_d0": ([f"theta_d0[{i}]" for i in range(controller.n_dynamic)],
                     "initial dynamic estimates"),
    }

    def signals(function: ca.Function, names, outputs: bool) -> list[dict]:
        rows = []
        for index, name in enumerate(names):
            size = function.size1_out(index) if outputs else function.size1_in(index)
            entries, unit = described[name]
            if name == "theta_k0":
                entries = [e.replace("theta_k_hat", "theta_k0") for e in entries]
            assert len(entries) == size, (name, len(entries), size)
            rows.append({"index": index, "name": name, "size": int(size), "entries": entries,
                         "unit": unit})
        return rows

    step = functions[f"{prefix}_step"]
    initial = functions[f"{prefix}_initial_state"]
    return {
        "format": LAYOUT_FORMAT,
        "controller": controller.name,
        "sizes": {"n": n, "m": m, "n_kinematic": controller.n_kinematic,
                  "n_dynamic": controller.n_dynamic, "state": len(state), "gains": len(gains)},
        "casadi": ca.__version__,
        "functions": {
            step.name(): {"inputs": signals(step, STEP_INPUTS, False),
                          "outputs": signals(step, STEP_OUTPUTS, True),
                          "work": _work(step)},
            initial.name(): {"inputs": signals(initial, INITIAL_INPUTS, False),
                             "outputs": signals(initial, ("state",), True),
                             "work": _work(initial)},
        },
    }


def _work(function: ca.Function) -> dict:
    return {"sz_arg": int(function.sz_arg()), "sz_res": int(function.sz_res()),
            "sz_iw": int(function.sz_iw()), "sz_w": int(function.sz_w())}


def _c_array(name: str, values) -> str:
    values = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(values)):
        raise ParameterError(f"{name} has a non-finite entry ({values.tolist()}); C99 has no "
                             "literal for it")
    body = ", ".join(repr(float(v)) for v in values) if values.size else "0.0"
    return f"static const double {name}[{max(1, values.size)}] = {{{body}}};\n"


def _data_header(prefix: str, controller, layout: dict, period: float, example) -> str:
    upper = prefix.upper()
    step_work = layout["functions"][f"{prefix}_step"]["work"]
    initial_work = layout["functions"][f"{prefix}_initial_state"]["work"]
    sizes = layout["sizes"]
    lines = [
        f"/* {prefix}_data.h: the exported {controller.name.upper()}'s numbers (written by "
        "adaptive-tracking export-c). */\n",
        f"#ifndef {upper}_DATA_H\n#define {upper}_DATA_H\n\n",
        f"#define {upper}_N {sizes['n']}  /* joints */\n",
        f"#define {upper}_M {sizes['m']}  /* task axes */\n",
        f"#define {upper}_NK {sizes['n_kinematic']}\n",
        f"#define {upper}_ND {sizes['n_dynamic']}\n",
        f"#define {upper}_NS {sizes['state']}  /* state entries */\n",
        f"#define {upper}_NG {sizes['gains']}  /* gain entries */\n",
    ]
    for key in ("sz_arg", "sz_res", "sz_iw", "sz_w"):
        size = max(step_work[key], initial_work[key], 1)
        lines.append(f"#define {upper}_{key.upper()} {size}\n")
    lines.append(f"\n/* the controller period (s) */\nstatic const double {upper}_PERIOD = "
                 f"{float(period)!r};\n")
    lines.append(_c_array(f"{upper}_GAINS", gain_vector(controller)))
    lines.append(_c_array(f"{upper}_THETA_K0", controller.theta_k0))
    lines.append(_c_array(f"{upper}_THETA_D0", controller.theta_d0))
    lines.append("\n/* one measurement and reference (the export's rest posture at rest), "
                 "for the timing run: q, dq, x, dx, reference */\n")
    for name, values in zip(("Q", "DQ", "X", "DX", "REFERENCE"), example):
        lines.append(_c_array(f"{upper}_EXAMPLE_{name}", values))
    lines.append(f"\n#endif /* {upper}_DATA_H */\n")
    return "".join(lines)


EXAMPLE_C = r"""/* example.c: one controller step of @PREFIX@ in a plain C loop.

   Build (C99, nothing but libm):
       cc -std=c99 -O2 -o example example.c @PREFIX@.c -lm

   ./example < steps.txt
       each input line holds one step's q (N), dq (N), x (M), dx (M), x_d (M), x_d' (M),
       x_d'' (M) separated by spaces (the layout of layout.json); each output line holds tau (N)
       and the two flags, with 17 significant digits. The state starts at
       @PREFIX@_initial_state(THETA_K0, THETA_D0, GAINS) and advances by one PERIOD per line.
   ./example --time COUNT
       runs COUNT steps on the example measurement and prints the median and the mean cost of
       one step in microseconds. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "@PREFIX@.h"
#include "@PREFIX@_data.h"

#define N @UPPER@_N
#define M @UPPER@_M
#define NS @UPPER@_NS

static const casadi_real *arg[@UPPER@_SZ_ARG];
static casadi_real *res[@UPPER@_SZ_RES];
static casadi_int iw[@UPPER@_SZ_IW];
static casadi_real w[@UPPER@_SZ_W];

static double state[NS], state_next[NS], rate[NS], tau[N], flags[2];
static double q[N], dq[N], x[M], dx[M], reference[3 * M];

static void initial_state(void) {
    arg[0] = @UPPER@_THETA_K0;
    arg[1] = @UPPER@_THETA_D0;
    arg[2] = @UPPER@_GAINS;
    res[0] = state;
    @PREFIX@_initial_state(arg, res, iw, w, 0);
}

/* one period: tau and the next state from the measurement and the reference */
static void step(void) {
    arg[0] = state; arg[1] = @UPPER@_GAINS; arg[2] = q; arg[3] = dq; arg[4] = x; arg[5] = dx;
    arg[6] = reference; arg[7] = &@UPPER@_PERIOD;
    res[0] = tau; res[1] = state_next; res[2] = rate; res[3] = flags;
    @PREFIX@_step(arg, res, iw, w, 0);
    memcpy(state, state_next, sizeof state);
}

static int read_values(double *values, int count) {
    int i;
    for (i = 0; i < count; ++i)
        if (scanf("%lf", &values[i]) != 1) return 0;
    return 1;
}

static double now(void) {
    struct timespec clock;
    clock_gettime(CLOCK_MONOTONIC, &clock);
    return (double)clock.tv_sec + 1e-9 * (double)clock.tv_nsec;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    int i;
    @PREFIX@_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > @UPPER@_SZ_ARG || sz_res > @UPPER@_SZ_RES || sz_iw > @UPPER@_SZ_IW
            || sz_w > @UPPER@_SZ_W) {
        fprintf(stderr, "work arrays too small for @PREFIX@_step\n");
        return 1;
    }
    initial_state();
    if (argc == 3 && strcmp(argv[1], "--time") == 0) {
        long count = atol(argv[2]), k;
        double *costs = malloc(sizeof(double) * (size_t)(count > 0 ? count : 1)), total = 0.0;
        if (count <= 0 || costs == NULL) return 1;
        memcpy(q, @UPPER@_EXAMPLE_Q, sizeof q);
        memcpy(dq, @UPPER@_EXAMPLE_DQ, sizeof dq);
        memcpy(x, @UPPER@_EXAMPLE_X, sizeof x);
        memcpy(dx, @UPPER@_EXAMPLE_DX, sizeof dx);
        memcpy(reference, @UPPER@_EXAMPLE_REFERENCE, sizeof reference);
        for (k = 0; k < count; ++k) {
            double start = now();
            step();
            costs[k] = now() - start;
            total += costs[k];
        }
        qsort(costs, (size_t)count, sizeof(double), by_value);
        printf("%ld steps: median %.3f us, mean %.3f us per step (flags %g %g)\n", count,
               1e6 * costs[count / 2], 1e6 * total / (double)count, flags[0], flags[1]);
        free(costs);
        return 0;
    }
    while (read_values(q, N) && read_values(dq, N) && read_values(x, M) && read_values(dx, M)
           && read_values(reference, 3 * M)) {
        step();
        for (i = 0; i < N; ++i) printf("%.17g ", tau[i]);
        printf("%g %g\n", flags[0], flags[1]);
    }
    return 0;
}
"""

README = """# {prefix}: the exported {controller} controller step

Written by `adaptive-tracking export-c`. The step is CasADi's generated code of the
controller's own laws (adaptive_tracking.compiled.step): C99, double precision, no dependency
but libm.

Build the example harness and run it:

    cc -std=c99 -O2 -o example example.c {prefix}.c -lm
    ./example --time 5000          # median cost of one step, microseconds
    ./example < steps.txt          # per line: q dq x dx x_d x_d' x_d'' -> tau, flags

In your own loop: compile {prefix}.c with your code, include {prefix}.h, and call

    {prefix}_initial_state({{theta_k0, theta_d0, gains}}, {{state}}, iw, w, 0);   /* once */
    {prefix}_step({{state, gains, q, dq, x, dx, reference, &h}},
                 {{tau, state_next, rate, flags}}, iw, w, 0);                  /* each period */
    /* then copy state_next into state; flags[0] (J_hat singular) or flags[1] (not finite)
       set: hold the last torque and stop */

with iw, w work arrays of {prefix_upper}_SZ_IW and {prefix_upper}_SZ_W entries
({prefix}_data.h). Sizes, order, entry names and units of every input and output: layout.json.
The numbers of this export (gains, initial estimates, period {period:g} s) are in
{prefix}_data.h; the gains are an input, so other gains need no new export.
"""


def check_prefix(prefix: str) -> str:
    """The C names' prefix, or ParameterError when it is not a C identifier."""
    if not (prefix.isidentifier() and prefix.isascii()):
        raise ParameterError(f"--name {prefix!r} is not a C identifier")
    return prefix


def export_c(controller, directory, prefix: str | None = None, period: float = 1e-3,
             joint_names=None, example=None) -> dict[str, Path]:
    """Write the C step, its header, the data header, example.c, layout.json and README.md
    into `directory` (module docstring); returns {kind: path}. prefix: the C names' prefix
    (default the controller's name: abttc_step, abttc_initial_state in abttc.c); `example`:
    (q, dq, x, dx, reference (3m)) for the harness's timing run (default zeros, where J_hat
    may well be singular: pass a posture away from singularities)."""
    prefix = check_prefix(prefix or controller.name)
    if controller.nq != controller.n:
        # the harness and the layout read q as N joint coordinates
        raise CompiledBackendUnsupported("continuous joints in the C export")
    if controller.task.orientation:  # the layout and the harness hold no rotation
        raise CompiledBackendUnsupported("pose tasks in the C export")
    # the layout names the resolved gains and starts the state from theta_d0 (base parameters):
    # it has no entries for the physical law's numbers, its full estimate or the filters
    if getattr(controller, "physical", None) is not None:
        raise CompiledBackendUnsupported(
            "the physically consistent adaptation (--adaptation physical) in the C export")
    if getattr(controller, "composite", None) is not None:
        raise CompiledBackendUnsupported("composite adaptation (--composite) in the C export")
    if not (np.isfinite(period) and period > 0):
        raise ParameterError(f"period={period!r} must be a positive number of seconds")
    functions = build_step_functions(controller, prefix)
    exported = {name: functions[name] for name in (f"{prefix}_step", f"{prefix}_initial_state")}
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    generator = ca.CodeGenerator(f"{prefix}.c", CODEGEN_OPTIONS)
    for function in exported.values():
        generator.add(function)
    generator.generate(str(directory) + "/")
    layout = layout_of(controller, exported, prefix, joint_names)
    layout["period"] = float(period)
    layout["values"] = {"gains": gain_vector(controller).tolist(),
                        "theta_k0": np.asarray(controller.theta_k0, float).tolist(),
                        "theta_d0": np.asarray(controller.theta_d0, float).tolist()}
    n, m = controller.n, controller.m
    if example is None:
        example = (np.zeros(n), np.zeros(n), np.zeros(m), np.zeros(m), np.zeros(3 * m))
    paths = {"source": directory / f"{prefix}.c", "header": directory / f"{prefix}.h",
             "data": directory / f"{prefix}_data.h", "example": directory / "example.c",
             "layout": directory / "layout.json", "readme": directory / "README.md"}
    paths["data"].write_text(_data_header(prefix, controller, layout, period, example))
    paths["example"].write_text(EXAMPLE_C.replace("@PREFIX@", prefix)
                                .replace("@UPPER@", prefix.upper()))
    paths["layout"].write_text(json.dumps(layout, indent=1) + "\n")
    paths["readme"].write_text(README.format(prefix=prefix, prefix_upper=prefix.upper(),
                                             controller=controller.name.upper(), period=period))
    return paths
