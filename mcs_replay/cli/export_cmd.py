"""The ``export`` command: the chosen generator setting as firmware code (C header, MicroPython module)."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from ..io import ReadOptions
from ..ticks import Window
from .app import State, app
from .common import QuietOpt, err, log_options, signal_specs

__all__ = ["export"]


@app.command("export")
@log_options()
def export(
    spec: Annotated[
        str | None,
        typer.Argument(
            metavar="SPEC",
            show_default="from --from",
            help="The generator setting, as the other commands take it: mcs:ratio=0.06, "
            "fd:tau=0.02,tau2=0.99, cf2:wn=20,zeta=0.9,hold=1, bd, sg:window=25,order=2.",
        ),
    ] = None,
    lang: Annotated[
        str,
        typer.Option(
            "--lang",
            metavar="c|micropython",
            help="c: one C99 header (static inline PREFIX_init/PREFIX_step); micropython: one module with a "
            "class PREFIX in CamelCase, step(x) -> (q, qd, qdd).",
        ),
    ] = "c",
    out: Annotated[
        Path | None,
        typer.Option(
            "-o", "--out", show_default="stdout", help="The file to write (.h for C, .py for MicroPython)."
        ),
    ] = None,
    prefix: Annotated[
        str | None,
        typer.Option(
            "--prefix",
            metavar="NAME",
            show_default="the generator's name",
            help="The name of the type and functions (C), or of the class in CamelCase (MicroPython).",
        ),
    ] = None,
    precision: Annotated[
        str,
        typer.Option(
            "--float",
            metavar="double|single",
            help="C only: single writes float throughout and states the worst error against double "
            "measured on the sample logs.",
        ),
    ] = "double",
    native: Annotated[
        bool, typer.Option("--native", help="MicroPython only: decorate step with @micropython.native.")
    ] = False,
    from_file: Annotated[
        Path | None,
        typer.Option(
            "--from",
            metavar="FILE",
            show_default="SPEC",
            help="Take the setting from a sweep --table (CSV/Parquet: the best by --metric), a tune --json "
            "result (its best) or a session file (its one filter or run, and its rate).",
        ),
    ] = None,
    metric: Annotated[
        str | None,
        typer.Option(
            "--metric",
            show_default="istae closed loop, rms_error open loop",
            help="With --from TABLE: the metric the best setting is chosen by (mean over its rows).",
        ),
    ] = None,
    axis: Annotated[
        str | None,
        typer.Option(
            "--axis", show_default="every axis", help="With --from TABLE: rank on this axis's rows only."
        ),
    ] = None,
    bench: Annotated[
        bool,
        typer.Option(
            "--bench/--no-bench",
            help="C: compile the step with the C compiler found ($CC, cc, gcc) and state its measured ns "
            "per step in the header (--no-bench: leave it out; the file then depends on the setting only).",
        ),
    ] = True,
    vectors: Annotated[
        Path | None,
        typer.Option(
            "--vectors",
            metavar="FILE.csv",
            show_default="not written",
            help="Write test vectors: tick, t_s, x, q, qd, qdd of the Python kernel on --log's setpoint, "
            "on the causal grid at the export rate (q0 = x at tick 0).",
        ),
    ] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            "--log", metavar="LOG", help="With --vectors: the log (any format the other commands read)."
        ),
    ] = None,
    setpoint: Annotated[
        str | None,
        typer.Option(
            "-s",
            "--setpoint",
            metavar="[NAME=]SELECTOR[*SCALE]",
            help="With --vectors: the setpoint in --log.",
        ),
    ] = None,
    *,
    read: ReadOptions,
    window: Window,
    quiet: QuietOpt = False,
) -> None:
    """Write the chosen generator as firmware code, its coefficients computed for the control rate.

    Example: mcs-replay export mcs:ratio=0.06 --rate 250 --lang c -o mcs.h --vectors hops.csv
    --log px4_quad_hops.ulg -s vehicle_rates_setpoint.roll
    """
    from ..exceptions import OutputError, SpecError
    from ..export import export_code
    from ..export.sources import best_of_table, from_tune_json, spec_from_session
    from ..spec import parse_filter_spec

    if precision not in ("double", "single"):
        raise SpecError(f"--float must be double or single, got {precision!r}")
    if (spec is None) == (from_file is None):
        raise SpecError("give the setting as SPEC or --from FILE (one of them)")
    given = (vectors is not None, log is not None, setpoint is not None)
    if any(given) and not all(given):
        raise SpecError("--vectors FILE.csv needs --log LOG and -s SELECTOR (and they need --vectors)")
    if (metric is not None or axis is not None) and (
        from_file is None or from_file.suffix.lower() not in (".csv", ".parquet")
    ):
        raise SpecError("--metric and --axis choose from a sweep table: give --from TABLE.csv")
    notes: tuple[str, ...] = ()
    rate = window.rate_hz
    if from_file is not None:
        suffix = from_file.suffix.lower()
        if suffix in (".csv", ".parquet"):
            chosen = best_of_table(from_file, metric, axis)
        elif suffix == ".json":
            chosen = from_tune_json(from_file)
        elif suffix == ".toml":
            from .session import load_session

            chosen = spec_from_session(load_session(from_file).options(), from_file)
        else:
            raise SpecError(
                "--from takes a sweep table (.csv, .parquet), a tune result (.json) or a session (.toml)",
                source=str(from_file),
            )
        parsed, notes = chosen.spec, chosen.notes
        if rate is None:
            rate = chosen.rate_hz
        elif chosen.rate_hz is not None and abs(chosen.rate_hz - rate) > 1e-9 * rate:
            notes = (
                *notes,
                f"Exported at --rate {rate:g} Hz; the setting was measured at {chosen.rate_hz:g} Hz.",
            )
        if rate is None:
            raise SpecError(f"give --rate HZ ({from_file.name} does not say the control rate)")
    else:
        assert spec is not None
        parsed = parse_filter_spec(spec)
        if rate is None:
            raise SpecError("give --rate HZ: the control rate the firmware runs the generator at")
    suffix = {"c": ".h", "micropython": ".py"}.get(lang)
    if out is not None and suffix is not None and out.suffix.lower() != suffix:
        raise OutputError(
            f"a {'C header' if lang == 'c' else 'MicroPython module'} ends in {suffix}", source=str(out)
        )
    if vectors is not None and vectors.suffix.lower() != ".csv":
        raise OutputError("the vectors go to a .csv file", source=str(vectors))
    command = shlex.join(["mcs-replay", *State.argv]) if State.argv else ""
    result = export_code(
        parsed,
        rate,
        lang,
        prefix=prefix,
        single=precision == "single",
        native=native,
        command=command,
        notes=notes,
        bench=bench,
    )
    if out is None:
        typer.echo(result.text, nl=False)
    else:
        from ..io.atomic import atomic_output

        with atomic_output(out) as tmp:
            Path(tmp).write_text(result.text, encoding="utf-8")
        if not quiet:
            err(f"mcs-replay: wrote {out} ({parsed.name} at {rate:g} Hz, {lang})")
    if vectors is not None:
        from ..export.vectors import log_vectors, write_vectors

        assert log is not None and setpoint is not None
        (sig,) = signal_specs([setpoint])
        vec = log_vectors(result.program, parsed.params, log, sig, read=read, window=window)
        write_vectors(vectors, vec)
        if not quiet:
            err(f"mcs-replay: wrote {vectors} ({vec.x.shape[0]} ticks of {vec.source} at {rate:g} Hz)")
