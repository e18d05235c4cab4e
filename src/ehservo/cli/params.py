"""``ehservo params``: a commented parameter-file template of every field, with unit, default and range."""

from __future__ import annotations

import click

from ehservo.cli._common import PLANT_NAMES, app, check_name


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


def template(plant: str = "linear3") -> str:
    """The template text: ``[plant]`` (Table 1) and, for the bench, ``[bench]``; it parses back to the defaults."""
    from ehservo.model.fields import BENCH_FIELDS, PLANT_FIELDS
    from ehservo.model.parameters import SystemParameters

    lines = [f"# ehservo parameter file: every field of the {plant} plant with its default "
             f"(ehservo params{' --plant ' + plant if plant != 'linear3' else ''}).",
             "# Give it with --params FILE. A bare number is SI; text carries a unit, as on the command line:",
             '# mt = "30kg", Ps = "5MPa", coulomb_force = "0.2kN". Fields left out keep these defaults.',
             "", "[plant]  # Table 1 of the paper (docs/equations.md)"]
    defaults = SystemParameters()
    for name, doc in PLANT_FIELDS.items():
        lines.append(f"# {doc.meaning} [{doc.unit}], valid {doc.valid}")
        lines.append(f"{name} = {_toml_value(getattr(defaults, name))}")
    if plant == "bench":
        from ehservo.model.bench_parameters import BenchParameters

        import dataclasses

        bench = BenchParameters()  # the bench's defaults (BenchPlant().bench), without loading numba
        lines += ["", "[bench]  # the virtual bench's effects beyond the linear model (docs/bench.md)"]
        for field in dataclasses.fields(BenchParameters):  # every field, described or not
            doc = BENCH_FIELDS.get(field.name)
            if doc is None:
                lines.append(f"# {field.name.replace('_', ' ')}: see docs/bench.md (a bare number, SI)")
            else:
                unit = "" if doc.unit == "bool" else f" [{doc.unit}]"
                lines.append(f"# {doc.meaning}{unit}, valid {doc.valid}")
            lines.append(f"{field.name} = {_toml_value(getattr(bench, field.name))}")
    return "\n".join(lines) + "\n"


@app.command()
@click.option("--plant", default="linear3", show_default=True, help="Plant: linear3, linear5, bench ([bench] too).")
def params(plant: str) -> None:
    """Print a commented TOML template of every parameter with its unit, default and valid range."""
    check_name("--plant", plant, PLANT_NAMES, "plant")
    click.echo(template(plant), nl=False)
