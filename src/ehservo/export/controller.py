"""A controller with its state source and DAQ as C99: ``ehservo_controller.h`` and friends.

``export_controller(setup, out)`` writes into ``out``::

    ehservo_controller.h   the API (struct with every state, init, step), the sample time,
                           gains and units; only libm
    ehservo_controller.c   init and step: the loop of ehservo.sim.loop for one period, from
                           the measured position to the command as ehservo logs ``u``
    ehs_kernels.h          the kernels (templates/ehs_kernels.h), ehs_layout.h their offsets
    ehs_check.c, golden.txt, Makefile
                           ``make check`` replays golden vectors recorded from ehservo runs
                           with the double build (bitwise: the check asks for equal bits) and
                           the float build (``-DEHS_REAL_FLOAT``, rms difference within ``FLOAT_TOL``)

One period of ``ehs_controller_step`` (``ehservo.sim.loop``)::

    y  = Q_adc(Kf y_meas)                  (an ADC reading stays on its grid)
    xh = state source update(y)            (observer, fd or levant)
    u  = controller(Kf [r, r', r'', r'''], xh)
    u  = inverse(u + z)                    (the actuator-path stage, ehservo.sim.actuator: integral
                                            action z of Kf r - y and the dead-band inverse; off by default)
    u  = clip(u, -u_limit, u_limit);  z += ki ts (Kf r - y) unless the limit holds u in the
                                           error's direction (anti-windup), |z| <= z_max
    u  = Q_dac(u)                          (returned: ehservo's logged ``u``)
    ua = u of delay_samples periods ago    (what the plant gets)
    state source predict(ua)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ehservo.export.csource import c_array, c_double, layout_header, template

__all__ = ["ControllerSetup", "EXPORTABLE_CONTROLLERS", "EXPORTABLE_ESTIMATORS", "FLOAT_TOL", "controller_sources",
           "float_tolerance", "golden_cases", "record_golden", "golden_text", "export_controller", "GAIN_UNITS"]

#: controllers with a C kernel, and the C function of each
EXPORTABLE_CONTROLLERS = {"pid": "ehs_pid_step", "smc": "ehs_smc_step", "dsvsc": "ehs_dsvsc_step"}
#: state sources with a C kernel: (update, predict or "")
EXPORTABLE_ESTIMATORS = {"observer": ("ehs_observer_update", "ehs_observer_predict"),
                         "fd": ("ehs_fd_update", ""), "levant": ("ehs_levant_update", "")}
#: the float build's tolerance in ``make check``: rms of the command difference [V] (see ehs_check.c)
FLOAT_TOL = 0.05
#: units of the packed gains (volt scale, docs/equations.md §1)
GAIN_UNITS = {
    "pid": {"kp": "V/V", "ki": "1/s", "kd": "s", "u0": "V"},
    "smc": {"c1": "1/s^2", "c2": "1/s", "eps": "V/s^3", "k": "1/s", "a2": "1/s^2", "a3": "1/s", "b": "1/s^3",
            "switching": "0 sign, 1 sat, 2 tanh", "phi": "V/s^2"},
    "dsvsc": {"a2": "1/s^2", "a3": "1/s", "b": "1/s^3", "u0": "V", "k": "V/V, V s/V, V s^2/V",
              "l": "V/V, V s/V, V s^2/V", "R": "Lyapunov matrix (row-major)", "q": "1", "mu0": "1", "mu": "1",
              "P": "1", "RB": "R B"},
}


@dataclass(frozen=True)
class ControllerSetup:
    """What the exported C reproduces: the loop's controller side on one plant.

    Parameters
    ----------
    controller : Controller
        pid, smc or dsvsc with its gains.
    plant : Plant
        The plant the golden vectors are recorded on (and whose defaults gave the rest).
    estimator : Estimator
        The state source (observer, fd or levant: the C gets only the measured position).
    daq : Daq
        Converters and delay (the sensor noise is the plant's, not the controller's).
    model : SystemParameters
        The design model (gains, observer, actuator limit ``u0``).
    ts : float
        Controller period [s].
    actuator : Actuator, optional
        The actuator-path stage (``ehservo.sim.actuator``: dead-band inverse, integral action);
        None or ``Actuator()``: off.
    """

    controller: object
    plant: object
    estimator: object
    daq: object
    model: object
    ts: float
    actuator: object = None

    def __post_init__(self) -> None:
        if self.controller.name not in EXPORTABLE_CONTROLLERS:
            raise ValueError(f"controller: no C export for {self.controller.name!r}; exportable: "
                             f"{', '.join(EXPORTABLE_CONTROLLERS)}")
        if self.estimator.name not in EXPORTABLE_ESTIMATORS:
            raise ValueError(f"estimator: the exported controller gets only the measured position; "
                             f"choose one of {', '.join(EXPORTABLE_ESTIMATORS)} (not {self.estimator.name!r})")

    def arrays(self) -> dict[str, np.ndarray]:
        """The packed arrays the loop hands the kernels (``cp, cs0, ep, es0, cfg``); ``cfg``
        carries the actuator-path stage as the loop packs it (``sim.simulation._loop_config``)."""
        from ehservo.sim.actuator import Actuator
        from ehservo.sim.simulation import _controller_state, _loop_config

        return {"cp": np.asarray(self.controller.pack(self.model, self.ts), dtype=np.float64),
                "cs0": np.asarray(_controller_state(self.controller, self.model), dtype=np.float64),
                "ep": np.atleast_1d(np.asarray(self.estimator.pack(self.model, self.ts), dtype=np.float64)),
                "es0": np.asarray(self.estimator.initial_state(), dtype=np.float64),
                "cfg": np.asarray(_loop_config(self.plant.params.Kf, self.model.u0, self.daq,
                                               self.actuator or Actuator()), dtype=np.float64)}


def float_tolerance(setup: ControllerSetup) -> float:
    """The float build's rms tolerance [V]: ``FLOAT_TOL``, or for the SMC's sign law its switching
    amplitude ``2 eps / b`` (float rounding moves the sign changes of ``s`` by a sample now and then)."""
    c = setup.controller
    if c.name == "smc" and c.switching == "sign":
        return max(FLOAT_TOL, 2.0 * c.eps / setup.model.b)
    return FLOAT_TOL


def _gain_comment(setup: ControllerSetup, cp: np.ndarray) -> list[str]:
    layout = setup.controller.layout
    units = GAIN_UNITS[setup.controller.name]
    lines = []
    for name, size in layout.fields:
        i = layout.index(name)
        vals = ", ".join(f"{v:.17g}" for v in cp[i:i + (size or 1)])
        lines.append(f" *   {name:<10} = {vals}  [{units.get(name, '')}]")
    return lines


def _stage_comment(setup: ControllerSetup) -> str:
    a = setup.actuator
    if a is None or a.is_off:
        return "off"
    parts = []
    if a.deadband:
        parts.append(f"dead-band inverse u_lap = {a.deadband!r} V, band {a.band_used!r} V")
    if a.ki:
        limit = a.integral_limit if a.integral_limit is not None else setup.model.u0
        parts.append(f"integral action ki = {a.ki!r} 1/s, |z| <= {limit!r} V")
    return "; ".join(parts) + " (ehservo.sim.actuator)"


def _header(setup: ControllerSetup, a: dict[str, np.ndarray]) -> str:
    from ehservo import __version__

    c, d = setup.controller, setup.daq
    n_log = max(len(c.signal_names), 1)
    gains = "\n".join(_gain_comment(setup, a["cp"]))
    return f"""/* ehservo_controller.h: the {c.name} controller with the {setup.estimator.name} state source and the DAQ
 * of the {setup.plant.name} plant, exported by ehservo {__version__} (ehservo export controller).
 *
 * Sample time     EHS_TS = {setup.ts!r} s: call ehs_controller_step once per period.
 * Feedback scale  EHS_KF = {setup.plant.params.Kf!r} V/m; actuator limit EHS_U_LIMIT = {setup.model.u0!r} V
 * DAQ             ADC {d.adc_bits} bits over +/-{d.adc_range!r} V, DAC {d.dac_bits} bits over +/-{d.dac_range!r} V
 *                 (0 bits = ideal), computation delay {d.delay_samples} sample(s)
 * State source    {setup.estimator.name} {setup.estimator.to_dict()["options"]}
 * Actuator stage  {_stage_comment(setup)}
 * Gains (packed as the simulation loop reads them; volt scale, docs/equations.md):
{gains}
 *
 * Only libm; no heap, no globals: every state is in ehs_controller. Build with
 * -ffp-contract=off for results bitwise equal to ehservo's; -DEHS_REAL_FLOAT for the float build.
 */
#ifndef EHSERVO_CONTROLLER_H
#define EHSERVO_CONTROLLER_H

#include "ehs_kernels.h"

#define EHS_TS {c_double(setup.ts)}
#define EHS_KF {c_double(setup.plant.params.Kf)}
#define EHS_U_LIMIT {c_double(setup.model.u0)}
#define EHS_N_CP {a["cp"].size}
#define EHS_N_CS {a["cs0"].size}
#define EHS_N_EP {a["ep"].size}
#define EHS_N_ES {a["es0"].size}
#define EHS_N_LOG {n_log}
#define EHS_N_QUEUE {max(d.delay_samples, 1)}

typedef struct {{
    ehs_real cp[EHS_N_CP];       /* controller gains (packed) */
    ehs_real cs[EHS_N_CS];       /* controller state */
    ehs_real ep[EHS_N_EP];       /* state source parameters (packed) */
    ehs_real es[EHS_N_ES];       /* state source state */
    ehs_real cfg[EHS_LOOP_SIZE]; /* Kf, u_limit, delay, noise, ADC, DAC, actuator stage (sim.loop.LOOP_LAYOUT) */
    ehs_real queue[EHS_N_QUEUE]; /* commands on their way through the delay */
    int head;
    ehs_real zi;                 /* integral term of the actuator stage [V] (0 when off) */
    ehs_real ua;                 /* the command the plant got this period (after the delay) */
    ehs_real xh[3];              /* last estimate [y, y', y''] in V, V/s, V/s^2 */
    ehs_real log[EHS_N_LOG];     /* controller signals ({", ".join(c.signal_names) or "none"}) */
}} ehs_controller;

void ehs_controller_init(ehs_controller *c);
double ehs_controller_step(ehs_controller *c, const double ref[4], double y_meas);
/* ref: r, r', r'', r''' in m, m/s, m/s^2, m/s^3; y_meas: measured position in m (as the ADC gives it);
   returns the command in V exactly as ehservo logs `u`: after the actuator limit and the DAC quantisation
   (the state source predicts with the applied command and the DAQ's delay, so the controller needs both);
   NaN if the controller's output is not finite (ehservo stops the run there) */

#endif /* EHSERVO_CONTROLLER_H */
"""


def _source(setup: ControllerSetup, a: dict[str, np.ndarray]) -> str:
    update, predict = EXPORTABLE_ESTIMATORS[setup.estimator.name]
    step = EXPORTABLE_CONTROLLERS[setup.controller.name]
    text = template("ehservo_controller.c")
    for key, value in {"@CP@": c_array(a["cp"]), "@CS0@": c_array(a["cs0"]), "@EP@": c_array(a["ep"]),
                       "@ES0@": c_array(a["es0"]), "@CFG@": c_array(a["cfg"]), "@STEP@": step,
                       "@UPDATE@": update, "@PREDICT@": predict or "EHS_NO_PREDICT"}.items():
        text = text.replace(key, value)
    return text


def controller_sources(setup: ControllerSetup) -> dict[str, str]:
    """The C files of the export by name (without the golden vectors)."""
    a = setup.arrays()
    return {"ehservo_controller.h": _header(setup, a), "ehservo_controller.c": _source(setup, a),
            "ehs_kernels.h": template("ehs_kernels.h"), "ehs_layout.h": layout_header(),
            "ehs_check.c": template("ehs_check.c"),
            "Makefile": template("Makefile").replace("@FLOAT_TOL@", f"{float_tolerance(setup):.4g}")}


def golden_cases(setup: ControllerSetup, *, duration: float = 1.5, seed: int = 0) -> dict[str, object]:
    """The references of the golden vectors: the paper's step and sine, and a random one.

    The random reference (seeded) is a quintic spline through positions drawn in
    +/-0.8 stroke every 40 ms: its derivatives change sign often and drive the command
    into the actuator limit.
    """
    from ehservo.sim.signals import SampledReference, Sine, Step

    rng = np.random.default_rng(seed)
    stroke = setup.plant.params.stroke
    times = np.arange(0.0, duration + 0.04, 0.04)
    values = rng.uniform(-0.8 * stroke, 0.8 * stroke, times.size)
    values[0] = 0.0
    return {"step": Step(final=0.02, at=0.1), "sine": Sine(amplitude=0.02, omega=0.4 * np.pi),
            "random": SampledReference(times, values, source=f"random seed {seed}")}


def record_golden(setup: ControllerSetup, reference, *, duration: float = 1.5, seed: int = 0) -> np.ndarray:
    """One ehservo closed-loop run on ``setup.plant``: rows ``[r, r', r'', r''', y_meas, u]``.

    ``y_meas`` is the ADC reading in m as ehservo logs it (the true position on an ideal DAQ,
    which the loop then reads as ``Kf x_pos`` without rounding); ``u`` the logged command.
    """
    from ehservo.sim.simulation import _reference_table, simulate

    res = simulate(setup.plant, setup.controller, reference, duration=duration, ts=setup.ts,
                   estimator=setup.estimator, daq=setup.daq, model=setup.model, rng=seed,
                   actuator=setup.actuator)
    ref = _reference_table(reference, duration, setup.ts)
    y_meas = res.signals.get("y_meas", res.y)
    return np.column_stack([ref, y_meas, res.u])


def golden_text(cases: dict[str, np.ndarray]) -> str:
    """``golden.txt``: per case a line ``case NAME ROWS``, then rows of 6 exact numbers."""
    out = [f"cases {len(cases)}"]
    for name, rows in cases.items():
        out.append(f"case {name} {rows.shape[0]}")
        out.extend(" ".join(repr(float(v)) for v in row) for row in rows)
    return "\n".join(out) + "\n"


def export_controller(setup: ControllerSetup, out: Path, *, duration: float = 1.5, seed: int = 0) -> list[Path]:
    """Write the C export into the folder ``out`` (created); return the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = dict(controller_sources(setup))
    golden = {name: record_golden(setup, ref, duration=duration, seed=seed)
              for name, ref in golden_cases(setup, duration=duration, seed=seed).items()}
    files["golden.txt"] = golden_text(golden)
    paths = []
    for name, text in files.items():
        path = out / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths
