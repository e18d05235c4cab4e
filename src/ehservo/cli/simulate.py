"""``ehservo simulate``: one closed loop."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import UserError, app, option_value, path_option


@app.command()
@click.option("--plant", help="Plant model: linear3 (default), linear5, bench.")
@click.option("--controller", help="pid (default), smc, stsmc, ismc, tsmc, dsvsc; or the one in --params.")
@click.option("--gains", help="Controller gains, e.g. 'kp=5,ki=0.5'.")
@click.option("--tuned", is_flag=True,
              help="Start from the GWO-tuned gains shipped with ehservo (smc, dsvsc; tuned on the bench).")
@click.option("--reference", help="'step:final=20mm,at=1s' (default) or 'sine:amp=20mm,omega=0.4pi'.")
@click.option("--duration", help="Run length: seconds, or with a unit (default 10).")
@click.option("--ts", help="Controller period: seconds, or with a unit (default 1ms).")
@click.option("--estimator", help="State source: full, fd, observer, levant (default: the plant's own; observer on the bench).")
@click.option("--substeps", type=int, help="Integrator sub-steps per period (nonlinear plants).")
@click.option("--seed", type=int, help="Seed of the sensor noise (default 0).")
@click.option("--load", help="External load force on the bench: '500N', 'step:final=1kN,at=2s', 'sine:amp=200N,omega=2pi'.")
@click.option("--params", type=path_option, help="TOML: [plant] parameters, optional [controller], [estimator], [daq], [bench].")
@click.option("--config", type=path_option, help="Repeat a run from its run.json (other options override it).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-run"),
              show_default=True, help="Output folder.")
def simulate(
    plant: Optional[str],
    controller: Optional[str],
    gains: Optional[str],
    tuned: bool,
    reference: Optional[str],
    duration: Optional[str],
    ts: Optional[str],
    estimator: Optional[str],
    substeps: Optional[int],
    seed: Optional[int],
    load: Optional[str],
    params: Optional[Path],
    config: Optional[Path],
    out: Path,
) -> None:
    """Simulate one closed loop; write timeseries.csv, metrics.json, run.json, response.png."""
    from ehservo.sim.config import RunSpec, build_plant, read_params_file, read_run_json
    from ehservo.control import CONTROLLERS, make_controller, parse_gains
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.simulation import default_daq, default_estimator
    from ehservo.model.registry import PLANTS
    from ehservo.sim.signals import parse_load, parse_reference
    from ehservo.core.units import parse_time_option

    base = read_run_json(config) if config is not None else None
    file = read_params_file(params) if params is not None else {}

    plant_name = plant or (base.plant.name if base else "linear3")
    if plant_name not in PLANTS:
        raise UserError(f"--plant: unknown plant {plant_name!r}; known: {', '.join(sorted(PLANTS))}")
    plant_params = file.get("params") or (base.plant.params if base else None)
    plant_obj = build_plant(plant_name, plant_params, file.get("bench"), source=f"--params: {params}")
    if (base is not None and plant is None and plant_params is base.plant.params
            and file.get("bench") is None):
        plant_obj = base.plant  # keep plant options stored in run.json

    file_ctrl = file.get("controller")
    ctrl_name = controller or (file_ctrl.name if file_ctrl else None) or (
        base.controller.name if base else "pid")
    if ctrl_name not in CONTROLLERS:
        raise UserError(
            f"--controller: unknown controller {ctrl_name!r}; known: {', '.join(sorted(CONTROLLERS))}"
        )
    if file_ctrl is not None and file_ctrl.name != ctrl_name:
        raise UserError(f"--params: {params} holds gains for {file_ctrl.name!r}, not {ctrl_name!r}")
    start = file_ctrl or (base.controller if base and base.controller.name == ctrl_name else None)
    from ehservo.control.defaults import plant_defaults

    # no gains from a file or a previous run: the plant may select defaults designed for it
    merged = dict(start.gains()) if start is not None else plant_defaults(plant_name, ctrl_name)
    if tuned:
        from ehservo.study.scenarios import load_tuned

        if file_ctrl is not None:
            raise UserError(f"--tuned: {params} already holds gains for {file_ctrl.name!r}; give one or the other")
        shipped = load_tuned()
        if ctrl_name not in shipped:
            raise UserError(
                f"--tuned: no shipped tuned gains for {ctrl_name!r}; shipped: {', '.join(sorted(shipped)) or 'none'}"
            )
        merged = dict(shipped[ctrl_name].gains)
    if gains:
        try:
            merged.update(parse_gains(gains))
        except ValueError as exc:
            raise UserError(f"--gains: {exc}") from None
    ctrl_obj = make_controller(ctrl_name, merged)

    ref = option_value(parse_reference, "--reference", reference) if reference else (
        base.reference if base else parse_reference("step:final=20mm,at=1s"))
    dur = option_value(parse_time_option, "--duration", duration) if duration else (
        base.duration if base else 10.0)
    period = option_value(parse_time_option, "--ts", ts) if ts else (base.ts if base else 1e-3)
    if estimator:
        est = option_value(make_estimator, "--estimator", estimator)
    else:
        est = file.get("estimator") or (base.estimator if base else None) or default_estimator(plant_obj)
    daq = file.get("daq") or (base.daq if base else None) or default_daq(plant_obj)
    spec = RunSpec(
        plant=plant_obj,
        controller=ctrl_obj,
        reference=ref,
        duration=dur,
        ts=period,
        substeps=substeps if substeps is not None else (base.substeps if base else None),
        estimator=est,
        daq=daq,
        model=base.model if base else None,
        seed=seed if seed is not None else (base.seed if base else 0),
        load=option_value(parse_load, "--load", load) if load else (base.load if base else None),
    )
    result = spec.run()
    files = result.write(out)
    metrics = result.metrics()
    shown = ", ".join(
        f"{k}={v:.4g}" for k, v in metrics.items()
        if v is not None and k in ("overshoot_pct", "settling_time_s", "amplitude_attenuation_pct",
                                   "phase_lag_deg", "rmse_m", "control_total_variation_v")
    )
    click.echo(f"{ctrl_name} on {plant_name}, {ref.spec()}: {shown}")
    click.echo(f"wrote {', '.join(str(p) for p in files.values())}")
