"""``ehservo excite``: an excitation sequence for an identification experiment."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import UserError, app, count_range, option_value, path_option

#: the generator in the first line of the file written (``ehservo.core.atomic.file_mark``)
GENERATOR = "ehservo excite"


def _band(text: str) -> tuple[float, float]:
    from ehservo.core.units import parse_quantity

    low, sep, high = text.partition("..")
    if not sep:
        raise ValueError(f"{text!r}: write low..high with a unit, e.g. 0.5..20Hz")
    unit = high.strip().lstrip("0123456789.eE+-").strip()
    if low.strip() and not low.strip().lstrip("0123456789.eE+-").strip():
        low = low.strip() + unit
    to_hz = 1.0 / (2.0 * math.pi)  # parse_quantity gives rad/s
    return (parse_quantity(low, "angular_frequency", name="band") * to_hz,
            parse_quantity(high, "angular_frequency", name="band") * to_hz)


@app.command()
@click.option("--kind", type=click.Choice(["chirp", "prbs", "multisine"]), required=True, help="Signal kind.")
@click.option("--amp", required=True, help="Peak amplitude with unit: '10mm' (reference) or '2V' (command).")
@click.option("--band", required=True, help="Frequency band, e.g. '0.5..20Hz'.")
@click.option("--duration", required=True, help="Length, e.g. '8s'.")
@click.option("--ts", default="1ms", show_default=True, help="Sampling period.")
@click.option("--sines", type=count_range("sines"), default=5, show_default=True, help="Sines of a multisine (fewer lines, more power in each).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="PRBS seed.")
@click.option("--params", type=path_option, help="TOML with [plant] (its stroke and u0 bound the amplitude).")
@click.option("--out", type=click.STRING, default="cmd.csv", show_default=True,
              help="Output CSV: t [s],r [m] (reference) or t [s],u [V] (command), below a first line "
                   "'# written by ehservo excite ...'; replaces only a file excite wrote.")
def excite(kind: str, amp: str, band: str, duration: str, ts: str, sines: int, seed: int,
           params: Optional[Path], out: str) -> None:
    """Write an excitation sequence; a length amplitude gives a reference for
    'simulate --reference file:OUT', a voltage one an open-loop command."""
    from ehservo.core.atomic import atomic_file, check_output_file, file_mark
    from ehservo.core.units import parse_quantity, parse_time_option

    check_output_file(out, generator=GENERATOR)
    from ehservo.identify.excite import design
    from ehservo.model.parameters import SystemParameters
    from ehservo.sim.config import read_params_file

    p = (read_params_file(params).get("params") if params is not None else None) or SystemParameters()
    if amp.strip().endswith("V"):
        amplitude, column, limit = option_value(lambda s: parse_quantity(s, "voltage", name="amp"),
                                                "--amp", amp), "u", p.u0
    else:
        amplitude, column, limit = option_value(lambda s: parse_quantity(s, "length", name="amp"),
                                                "--amp", amp), "r", p.stroke
    f_band = option_value(_band, "--band", band)
    dur = option_value(parse_time_option, "--duration", duration)
    period = option_value(parse_time_option, "--ts", ts)
    from ehservo.core.budget import check_run_size

    check_run_size(dur, period, states=0, signals=0, log=False)  # before the sequence is built
    try:
        sig = design(kind, amplitude=amplitude, band=f_band, duration=dur, ts=period, n_sines=sines,
                     column=column, limit=limit, rng=seed)
    except ValueError as exc:
        raise UserError(f"excite: {exc}") from None
    with atomic_file(out, generator=GENERATOR) as tmp:
        sig.to_csv(tmp, comment=f"{file_mark(GENERATOR)}: {kind} {f_band[0]:g}..{f_band[1]:g} Hz, "
                                f"peak {amplitude:g} {'m' if column == 'r' else 'V'}, {dur:g} s at {period:g} s")
    unit = "m" if column == "r" else "V"
    click.echo(f"{kind} {f_band[0]:g}..{f_band[1]:g} Hz, peak {amplitude:g} {unit}, {dur:g} s at {period:g} s: "
               f"wrote {out} (columns t, {column})")
