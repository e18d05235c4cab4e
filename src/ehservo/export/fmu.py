"""FMI 2.0 co-simulation FMUs of ehservo's plants and exported controllers.

An FMU is a zip file::

    modelDescription.xml          variables, units, default experiment (ts)
    sources/                      every C file (any tool can rebuild the binary): fmi2_wrapper.c,
                                  ehs_fmu_model.h (generated), the kernels, fmpy's FMI 2 headers
    binaries/linux64/<id>.so      built here with gcc -std=c99 -Wall -Werror -ffp-contract=off -O2

One communication step is the exported controller period ``ts`` (or a whole number of them);
a plant FMU advances over it exactly as ehservo's loop does: the linear plants by their ZOH
matrices, the bench by ``substeps`` classic RK4 sub-steps with the command held
(``integrator="rk4"``). ``validate`` runs ``fmpy.validation.validate_fmu``.
"""

from __future__ import annotations

import math

import hashlib
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from ehservo.export.build import compile_shared
from ehservo.export.csource import c_array, c_double, layout_header, template

__all__ = ["Variable", "FmuModel", "plant_fmu_model", "controller_fmu_model", "write_fmu", "validate",
           "FMI_HEADERS"]

#: fmpy's copies of the FMI 2.0 headers, shipped in ``sources/``
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

#: SI base-unit exponents of the units the FMUs use (FMI 2.0 BaseUnit)
_UNITS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s^2": {"m": 1, "s": -2}, "m/s^3": {"m": 1, "s": -3},
          "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "N": {"kg": 1, "m": 1, "s": -2},
          "Pa": {"kg": 1, "m": -1, "s": -2}, "s": {"s": 1}, "1/s": {"s": -1}, "A": {"A": 1},
          "A/s": {"A": 1, "s": -1}, "m2": {"m": 2}, "m3": {"m": 3}, "1/kg": {"kg": -1},
          "N.s/m": {"kg": 1, "s": -1}, "m3/(s.Pa)": {"kg": -1, "m": 4, "s": 1}, "m3/s": {"m": 3, "s": -1},
          "rad/s": {"rad": 1, "s": -1}, "Pa.s/m3": {"kg": 1, "m": -4, "s": -1}, "s/m": {"m": -1, "s": 1}, "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1}}

#: units of the bench's packed fields (BENCH_LAYOUT); "" = dimensionless or not an SI power
BENCH_UNITS = {"Ps": "Pa", "beta_e": "Pa", "Ap": "m2", "V0": "m3", "inv_mt": "1/kg", "Bp": "N.s/m",
               "Kc": "m3/(s.Pa)", "Cip": "m3/(s.Pa)", "Cep": "m3/(s.Pa)", "K_orifice": "", "Q_rated": "m3/s",
               "dp_t": "Pa", "omega_sv": "rad/s", "xi_sv": "", "g_cmd": "", "amp_limit": "", "xv_max": "",
               "Fc": "N", "Fs": "N", "inv_vs": "s/m", "inv_vt": "s/m", "stroke": "m", "lambda_max": "1/s",
               "V02": "m3", "p_atm": "Pa", "supply_gain": "Pa.s/m3", "inv_tau": "1/s",
               "spool_rate": "1/s"}


@dataclass(frozen=True)
class Variable:
    """One scalar variable of an FMU (value reference = its index among reals or integers)."""

    name: str
    causality: str          # input, output, parameter
    variability: str        # continuous, discrete, fixed, tunable, constant
    start: float | None
    unit: str = ""
    description: str = ""
    c_ref: str = ""         # the C lvalue in ehs_model (``m->x[0]``)
    integer: bool = False


@dataclass(frozen=True)
class FmuModel:
    """What ``write_fmu`` needs: identifier, description, variables and the model's C."""

    identifier: str
    description: str
    variables: tuple[Variable, ...]
    model_c: str              # ehs_fmu_model.h without the variable table
    sources: dict[str, str]   # further files of sources/
    ts: float
    period_name: str = "ts"

    def reals(self) -> list[Variable]:
        return [v for v in self.variables if not v.integer]

    def ints(self) -> list[Variable]:
        return [v for v in self.variables if v.integer]


def _bind(model: FmuModel, guid: str) -> str:
    reals, ints = model.reals(), model.ints()
    period = next(i for i, v in enumerate(reals) if v.name == model.period_name)
    lines = [f'#define EHS_GUID "{guid}"', f"#define EHS_N_REALS {len(reals)}", f"#define EHS_N_INTS {len(ints)}",
             f"#define EHS_PERIOD_VR {period}", "",
             "static void model_bind(ehs_model *m, double **reals, int **ints)", "{"]
    lines += [f"    reals[{i}] = &{v.c_ref}; /* {v.name} */" for i, v in enumerate(reals)]
    lines += [f"    ints[{i}] = &{v.c_ref}; /* {v.name} */" for i, v in enumerate(ints)]
    if not ints:
        lines.append("    (void)ints;")
    lines += ["}", "", "/* inputs always; tunable parameters always; fixed ones before initialisation */",
              "static int model_settable(unsigned vr, int initialized)", "{", "    switch (vr) {"]
    for i, v in enumerate(reals):
        if v.causality == "input" or v.variability == "tunable":
            lines.append(f"    case {i}: return 1;")
        elif v.causality == "parameter" and v.variability == "fixed":
            lines.append(f"    case {i}: return !initialized;")
    lines += ["    default: return 0;", "    }", "}", "", "#endif", ""]
    return "\n".join(lines)


def _unit_xml(variables: Sequence[Variable]) -> list[str]:
    used = sorted({v.unit for v in variables if v.unit})
    if not used:
        return []
    out = ["  <UnitDefinitions>"]
    for u in used:
        base = " ".join(f'{k}="{e}"' for k, e in _UNITS[u].items())
        out.append(f'    <Unit name={quoteattr(u)}><BaseUnit {base}/></Unit>')
    return out + ["  </UnitDefinitions>"]


def _xml(model: FmuModel, guid: str, source_files: Sequence[str]) -> str:
    from ehservo import __version__

    files = "\n".join(f'      <File name="{n}"/>' for n in source_files)
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" modelName="{model.identifier}" guid="{guid}"',
           f'  description={quoteattr(model.description)}',
           f'  generationTool="ehservo {__version__}" variableNamingConvention="flat" numberOfEventIndicators="0">',
           f'  <CoSimulation modelIdentifier="{model.identifier}" canHandleVariableCommunicationStepSize="true"',
           '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true">',
           "    <SourceFiles>", files, "    </SourceFiles>", "  </CoSimulation>"]
    out += _unit_xml(model.variables)
    out.append(f'  <DefaultExperiment startTime="0.0" stepSize="{model.ts!r}"/>')
    out.append("  <ModelVariables>")
    outputs = []
    reals, ints = model.reals(), model.ints()
    index = 0
    for kind, group in (("Real", reals), ("Integer", ints)):
        for vr, v in enumerate(group):
            index += 1
            if v.causality == "output":
                outputs.append(index)
            attrs = f'name={quoteattr(v.name)} valueReference="{vr}" causality="{v.causality}" ' \
                    f'variability="{v.variability}"'
            if v.causality == "output":
                attrs += ' initial="exact"'
            if v.description:
                attrs += f" description={quoteattr(v.description)}"
            start = ""
            if v.start is not None:
                start = f' start="{int(v.start)}"' if v.integer else f' start="{_xs_double(v.start)}"'
            unit = f" unit={quoteattr(v.unit)}" if v.unit and not v.integer else ""
            out.append(f"    <ScalarVariable {attrs}><{kind}{start}{unit}/></ScalarVariable>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    if outputs:
        out.append("    <Outputs>")
        out += [f'      <Unknown index="{i}" dependencies=""/>' for i in outputs]
        out.append("    </Outputs>")
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def _fmi_headers() -> dict[str, str]:
    import fmpy

    folder = Path(fmpy.__file__).parent / "c-code"
    return {name: (folder / name).read_text(encoding="utf-8") for name in FMI_HEADERS}


def write_fmu(model: FmuModel, path: Path) -> Path:
    """Build the FMU ``path`` (sources, linux64 binary, model description); atomic."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"--out: the folder {path.parent} does not exist")
    sources = {"fmi2_wrapper.c": template("fmi2_wrapper.c"), **model.sources, **_fmi_headers()}
    digest = hashlib.sha256(model.model_c.encode() + "".join(sorted(sources.values())).encode())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    sources["ehs_fmu_model.h"] = model.model_c + _bind(model, guid)
    with tempfile.TemporaryDirectory(prefix=".ehservo-fmu-", dir=path.parent) as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        for name, text in sources.items():
            (src / name).write_text(text, encoding="utf-8")
        binary = tmp / "binaries" / "linux64" / f"{model.identifier}.so"
        binary.parent.mkdir(parents=True)
        compile_shared([src / "fmi2_wrapper.c"], binary, include=[src])
        (tmp / "modelDescription.xml").write_text(_xml(model, guid, ["fmi2_wrapper.c"]), encoding="utf-8")
        partial = tmp / "out.fmu"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(tmp / "modelDescription.xml", "modelDescription.xml")
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.write(binary, f"binaries/linux64/{binary.name}")
        shutil.move(str(partial), str(path))
    return path


def validate(path: Path) -> list[str]:
    """fmpy's validation problems of the FMU (empty: valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


# ------------------------------------------------------------------------------- plants
_PLANT_C = """/* ehs_fmu_model.h: the {name} plant of ehservo as an FMU model (generated). */
#ifndef EHS_FMU_MODEL_H
#define EHS_FMU_MODEL_H
#include "ehs_plant.h"

#define EHS_NX {nx}
#define EHS_NPP {npp}

typedef struct {{
    double pp[EHS_NPP]; /* packed parameters (BenchPlant.pack / LinearPlant.pack) */
    double x[EHS_NX];   /* state = outputs */
    double x0[EHS_NX];  /* initial state (parameters) */
    double u, load, ts;
    int nsub;
}} ehs_model;

static const double PP0[EHS_NPP] = {pp};
static const double X00[EHS_NX] = {x0};

static void model_defaults(ehs_model *m)
{{
    for (int i = 0; i < EHS_NPP; i++)
        m->pp[i] = PP0[i];
    for (int i = 0; i < EHS_NX; i++)
        m->x[i] = m->x0[i] = X00[i];
    m->u = 0.0;
    m->load = 0.0;
    m->ts = {ts};
    m->nsub = {nsub};
}}

static int model_start(ehs_model *m)
{{
    for (int i = 0; i < EHS_NX; i++)
        m->x[i] = m->x0[i];
    return m->ts > 0.0 && m->nsub >= 1;
}}

/* one controller period with u and load held (ehservo.sim.loop: plant_step) */
static int model_period(ehs_model *m)
{{
    {step};
    for (int i = 0; i < EHS_NX; i++)
        if (!isfinite(m->x[i]))
            return 0;
    return 1;
}}
"""


def plant_fmu_model(plant, ts: float, substeps: int | None = None) -> FmuModel:
    """The FMU model of ``plant`` (bench, linear3 or linear5) at controller period ``ts``."""
    from ehservo.model.bench import BENCH_LAYOUT, BenchPlant

    is_bench = isinstance(plant, BenchPlant)
    pp = np.asarray(plant.pack(plant.params, ts), dtype=np.float64)
    x0 = np.asarray(plant.initial_state(), dtype=np.float64)
    nsub = plant.default_substeps if substeps is None else int(substeps)
    if is_bench:
        step = "ehs_bench_step(m->pp, m->x, m->u, m->load, m->ts, m->nsub)"
        how = f"RK4 with {nsub} sub-steps per period (ehservo's integrator=\"rk4\")"
    else:
        step = "ehs_linear_step(m->pp, m->x, m->u)"
        how = "exact zero-order-hold matrices Ad, Bd of the exported period"
    c = _PLANT_C.format(name=plant.name, nx=x0.size, npp=pp.size, pp=c_array(pp), x0=c_array(x0),
                        ts=c_double(ts), nsub=nsub, step=step)
    units = plant.state_units
    v: list[Variable] = [Variable(n, "output", "continuous", float(x0[i]), _known(u), f"plant state {n}", f"m->x[{i}]")
                         for i, (n, u) in enumerate(zip(plant.state_names, units))]
    v.append(Variable("u", "input", "continuous", 0.0, "V", "command at the servo amplifier", "m->u"))
    v.append(Variable("F_load", "input", "continuous", 0.0, "N",
                      "external load force" + ("" if is_bench else " (no effect: the linear models have no load)"),
                      "m->load"))
    v.append(Variable("ts", "parameter" if is_bench else "local", "fixed" if is_bench else "constant", ts, "s",
                      "controller period = communication step", "m->ts"))
    v += [Variable(f"{n}_start", "parameter", "fixed", float(x0[i]), _known(u), f"initial {n}", f"m->x0[{i}]")
          for i, (n, u) in enumerate(zip(plant.state_names, units))]
    if is_bench:
        for name in BENCH_LAYOUT.names:
            i = BENCH_LAYOUT.index(name)
            flag = name.startswith("f_")
            v.append(Variable(name, "parameter", "fixed" if flag or name == "lambda_max" else "tunable",
                              float(pp[i]), BENCH_UNITS.get(name, ""), _bench_doc(name), f"m->pp[{i}]"))
        v.append(Variable("substeps", "parameter", "fixed", nsub, "", "RK4 sub-steps per period", "m->nsub",
                          integer=True))
    else:
        n = x0.size
        for i in range(n):
            for j in range(n):
                v.append(Variable(f"Ad_{i + 1}_{j + 1}", "local", "constant", float(pp[1 + i * n + j]), "",
                                  "ZOH state matrix at ts", f"m->pp[{1 + i * n + j}]"))
        for i in range(n):
            v.append(Variable(f"Bd_{i + 1}", "local", "constant", float(pp[1 + n * n + i]), "",
                              "ZOH input matrix at ts", f"m->pp[{1 + n * n + i}]"))
    desc = (f"ehservo {plant.name} plant, states in SI; one communication step = ts = {ts!r} s, integrated by "
            f"the {how}")
    return FmuModel(f"ehservo_{plant.name}", desc, tuple(v), c,
                    {"ehs_plant.h": template("ehs_plant.h"), "ehs_layout.h": layout_header()}, ts)


def _xs_double(value: float) -> str:
    """``value`` in the XML Schema ``xs:double`` lexical space (``INF``, ``-INF``, ``NaN``, else the
    shortest round-trip repr): an effect switched off packs an infinite limit (an amplifier
    without a limit, a spool without a speed limit), which ``repr`` writes as ``inf``."""
    value = float(value)
    if value != value:
        return "NaN"
    if value in (math.inf, -math.inf):
        return "INF" if value > 0 else "-INF"
    return repr(value)


def _known(unit: str) -> str:
    return unit if unit in _UNITS else ""


def _bench_doc(name: str) -> str:
    docs = {"inv_mt": "1 / moving mass", "inv_vs": "1 / Stribeck velocity", "inv_vt": "1 / friction smoothing "
            "velocity", "V0": "chamber volume at mid-stroke (Vt/2 + dead volume)", "g_cmd": "Ka / rated current",
            "lambda_max": "largest eigenvalue estimate for the RK4 step check", "amp_limit": "spool command limit",
            "xv_max": "spool stop (normalised)", "K_orifice": "orifice coefficient [m3/(s Pa^0.5)]",
            "V02": "chamber 2 volume at mid-stroke", "lap": "spool lap (fraction of the rated opening)",
            "friction_ratio": "retraction / extension friction", "air_ratio": "air fraction / (1 - air fraction)",
            "inv_n": "1 / polytropic index of the air", "p_atm": "atmospheric pressure",
            "log_p_atm": "log of the atmospheric pressure in Pa", "supply_gain": "supply drop / rated flow",
            "inv_tau": "1 / supply time constant",
            "spool_rate": "largest spool speed (rated openings per second)"}
    if name.startswith("f_"):
        return f"effect switch {name[2:]} (1 on, 0 off)"
    return docs.get(name, f"bench parameter {name} (BenchPlant.pack)")


# ------------------------------------------------------------------------------- controller
_CONTROLLER_C = """/* ehs_fmu_model.h: an exported ehservo controller as an FMU model (generated). */
#ifndef EHS_FMU_MODEL_H
#define EHS_FMU_MODEL_H
#include "ehservo_controller.h"

typedef struct {{
    ehs_controller c;
    double ref[4], y_meas, u, u_applied, ts;
}} ehs_model;

static void model_defaults(ehs_model *m)
{{
    ehs_controller_init(&m->c);
    for (int i = 0; i < 4; i++)
        m->ref[i] = 0.0;
    m->y_meas = m->u = m->u_applied = 0.0;
    m->ts = EHS_TS;
}}

static int model_start(ehs_model *m)
{{
    (void)m;
    return 1;
}}

/* one controller period: the command from the inputs at the start of the step */
static int model_period(ehs_model *m)
{{
    m->u = ehs_controller_step(&m->c, m->ref, m->y_meas);
    m->u_applied = m->c.ua;
    return isfinite(m->u);
}}
"""


def controller_fmu_model(setup, sources: dict[str, str]) -> FmuModel:
    """The FMU model of an exported controller (``ehservo.export.controller``)."""
    c = setup.controller
    v = [Variable("u", "output", "discrete", 0.0, "V", "command after the limit and the DAC (ehservo's u)", "m->u"),
         Variable("u_applied", "output", "discrete", 0.0, "V",
                  "the command the plant gets after the DAQ delay: connect it to the plant's u", "m->u_applied")]
    for i, (n, u) in enumerate((("r", "m"), ("r_dot", "m/s"), ("r_ddot", "m/s^2"), ("r_dddot", "m/s^3"))):
        v.append(Variable(n, "input", "discrete", 0.0, u, f"reference {n}", f"m->ref[{i}]"))
    v.append(Variable("y_meas", "input", "discrete", 0.0, "m", "measured position (ADC reading)", "m->y_meas"))
    v.append(Variable("ts", "local", "constant", setup.ts, "s", "controller period = communication step",
                      "m->ts"))
    layout = c.layout
    for name, size in layout.fields:
        i0 = layout.index(name)
        for j in range(size or 1):
            full = name if (size or 1) == 1 else f"{name}_{j + 1}"
            v.append(Variable(full, "parameter", "tunable", float(setup.arrays()["cp"][i0 + j]), "",
                              f"packed gain {full} [{_gain_unit(c.name, name)}]", f"m->c.cp[{i0 + j}]"))
    files = {k: t for k, t in sources.items() if k.endswith((".h", ".c")) and k != "ehs_check.c"}
    desc = (f"ehservo {c.name} controller with the {setup.estimator.name} state source and the DAQ of the "
            f"{setup.plant.name} plant; one communication step = ts = {setup.ts!r} s")
    model = FmuModel(f"ehservo_{c.name}_controller", desc, tuple(v), _CONTROLLER_C.format(),
                     {k: t for k, t in files.items() if k != "ehservo_controller.c"}, setup.ts)
    # the controller's C is compiled with the wrapper: included as a second translation unit
    return _with_controller_c(model, files["ehservo_controller.c"])


def _gain_unit(controller: str, name: str) -> str:
    from ehservo.export.controller import GAIN_UNITS

    return GAIN_UNITS.get(controller, {}).get(name, "")


def _with_controller_c(model: FmuModel, c_text: str) -> FmuModel:
    from dataclasses import replace

    srcs = dict(model.sources)
    srcs["ehservo_controller.c"] = c_text
    # one translation unit keeps the build a single gcc call: the wrapper includes the model header,
    # which includes the controller's header; the controller's C is appended to the model header
    return replace(model, sources=srcs, model_c=model.model_c.replace(
        '#include "ehservo_controller.h"', '#include "ehservo_controller.h"\n#include "ehservo_controller.c"'))
