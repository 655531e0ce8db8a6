"""``ev3drive map``: the pass rate of Kc feedback over a Kc x Ts x delay grid, as a heat map."""

from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, handle_errors, note, out_console, print_json, progress
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    LabOpt,
    MaxFileMbOpt,
    PresetOpt,
    allow_implausible_opt,
    number,
    number_list,
    preset_name,
    scheduler_address,
    whole,
)
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.validate.passmap import MAX_MAP_CELLS
from ev3drive.validate.runner import DEFAULT_CHUNK, open_client

Opt = typer.Option


def parse_grid(option: str, text: str, *, max_points: int = MAX_MAP_CELLS) -> list[float]:
    """A grid axis: ``lo:hi:n`` (n evenly spaced values, ends included) or a list ``a,b,c``.

    Parameters
    ----------
    option : str
        The option, for the message.
    text : str
        What the user typed.
    max_points : int
        The largest number of values accepted.

    Returns
    -------
    list of float

    Raises
    ------
    ParameterError
        A malformed range, a count that is not a whole number >= 1, or a bad list element.
    """
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ParameterError(option, text, "a range is lo:hi:n (e.g. 2:6:81)")
        try:
            lo, hi = number(parts[0]), number(parts[1])
            n = whole(1, max_points)(parts[2])
        except typer.BadParameter as exc:
            raise ParameterError(option, text, exc.message) from None
        if hi < lo:
            raise ParameterError(option, text, "hi must not be below lo")
        return [float(v) for v in np.linspace(lo, hi, n)] if n > 1 else [lo]
    values = number_list(option, text)
    assert values is not None
    if len(values) > max_points:
        raise ParameterError(option, text, f"at most {max_points} values")
    return values


@app.command("map")
@handle_errors
def map_cmd(
    kc: Annotated[str, Opt("--kc", "--Kc", help="Gains Kc, %/deg: lo:hi:n or a list "
                  "a,b,c.")] = "2:6:81",
    ts: Annotated[str | None, Opt("--ts", "--Ts", help="Sample periods Ts, s: a list or "
                  "lo:hi:n. (default: the lab's)")] = None,
    delay: Annotated[str, Opt("--delay", help="Computation delays, samples: 0, 1 or 0,1.")
                     ] = "0",
    robots: Annotated[int, Opt("--robots", parser=whole(1, 100_000), help="Random robots per "
                      "cell (the same robots in every cell), 1 to 100000.")] = 200,
    seed: Annotated[int, Opt("--seed", parser=whole(0), help="Seed of the robots (>= 0).")
                    ] = 0,
    disturbance: Annotated[bool, Opt("--disturbance", help="Run with the wheel pushes on "
                           "(SW5).")] = False,
    workers: Annotated[int | None, Opt("--workers", parser=whole(1, 64), help="Run on a "
                       "local Dask cluster of N worker processes.")] = None,
    scheduler: Annotated[str | None, Opt("--scheduler", parser=scheduler_address,
                         help="Run on an existing Dask "
                         "cluster, e.g. tcp://host:8786.")] = None,
    chunk_size: Annotated[int, Opt("--chunk-size", parser=whole(1, 1_000_000),
                          help="Robots per chunk.")] = DEFAULT_CHUNK,
    population: Annotated[Path | None, Opt("--population", help="Robot population file "
                          "(TOML/JSON).")] = None,
    params: Annotated[Path | None, Opt("--params", help="Parameter file (TOML, sidecar JSON "
                      "or Robot_model_param.m).")] = None,
    preset: PresetOpt = None,
    out: Annotated[str | None, Opt("--out", help="Write map.json, map.csv and map.png here "
                   "(checked before the runs).")] = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, Opt("--json", help="Print the map as JSON on stdout.")] = False,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Pass rate of Kc feedback (and the worst value of each spec) over Kc x Ts x delay, on
    the same random robots in every cell; a heat map with the region where every robot passes
    outlined. In a lab (--lab, or the current folder's) the robot and the conditions are the
    lab's; --kc is the grid, not the lab's chosen gain."""
    from ev3drive.lab import resolve
    from ev3drive.validate.passmap import pass_rate_map
    from ev3drive.validate.population import load_population, preset_population

    if workers is not None and scheduler is not None:
        raise ParameterError("--workers", workers, "give --workers or --scheduler, not both")
    kcs = parse_grid("--kc", kc)
    if min(kcs) <= 0:
        raise ParameterError("--kc", kc, "gains must be > 0")
    delays = parse_grid("--delay", delay, max_points=2)
    if any(d not in (0.0, 1.0) for d in delays) or len(set(delays)) != len(delays):
        raise ParameterError("--delay", delay, "each delay is 0 or 1, once")
    out_path = check_out_dir("--out", out) if out is not None else None
    tss_given = parse_grid("--ts", ts) if ts is not None else None
    # the one resolution of the robot and the conditions (ThDotRef, SqWaveFreq, Ts when no
    # --ts grid); the grid's Kc replace any chosen gain, so no controller line
    res = resolve(params=params, lab=lab, use_cwd_lab=True, allow_implausible=allow_implausible,
                  conditions={"ts_s": tss_given[0] if tss_given and len(tss_given) == 1
                              else None},
                  config={"preset": preset_name(preset)})
    config = res.config
    tss = tss_given if tss_given is not None else [config.lab.ts_s]
    if min(tss) <= 0:
        raise ParameterError("--ts", ts, "sample periods must be > 0")
    cells = len(kcs) * len(tss) * len(delays)
    if cells > MAX_MAP_CELLS:
        raise ParameterError("--kc", kc, f"the grid has {cells} cells, above {MAX_MAP_CELLS}")
    from ev3drive.sim.bounds import check_work

    # each robot of each cell is a verification (two detailed runs): said before it starts
    check_work("robot-runs", cells * robots, f"--robots ({robots}) x cells ({cells}: --kc x "
               "--ts x --delay)", allow=allow_implausible)
    pop = (load_population(population) if population is not None
           else preset_population(preset_name(preset) or "lab"))
    note(f"map: {cells} cells x {robots} robots")
    with open_client(workers, scheduler) as (client, threads), \
            progress(f"{cells} cells", 1) as update:
        m = pass_rate_map(kcs, tss, [int(d) for d in delays], robots=robots, seed=seed,
                          lab=config.lab, robot=config.robot, population=pop,
                          disturbance=disturbance, chunk_size=chunk_size, client=client,
                          threads=threads, on_chunk=lambda done, total: update(
                              done, f"chunk {done}/{total}", total=total))
    doc = {**m.to_dict(), "versions": versions(), "sources": res.to_dict()}
    if out_path is not None:
        from ev3drive.plots.certmap import plot_pass_rate_map
        from ev3drive.plots.common import save_figure

        with staged_output(out_path, owner="map") as stage:
            write_json(stage / "map.json", doc)
            rows = m.rows()
            with open(stage / "map.csv", "w", newline="", encoding="utf-8") as f:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
            save_figure(plot_pass_rate_map(m), stage / "map.png")
    if json_out:
        print_json(doc)
        return
    lines = res.lines(model=False, controllers="none", robot=True)
    if tss_given is not None and len(tss_given) > 1:
        grid = f"Ts = the --ts grid of {len(tss_given)}"
        lines = [re.sub(r"Ts = [^,]+", grid, ln, count=1) if ln.startswith("conditions:")
                 else ln for ln in lines]
    print_sources(lines)
    t = Table(title=f"pass rate of Kc over {robots} robots per cell (seed {seed})")
    for c in ("delay", "Ts (s)", "Kc where every robot passes", "best pass rate"):
        t.add_column(c)
    for d, dl in enumerate(m.delays):
        for i, tsv in enumerate(m.ts_s):
            ok = m.kc[m.feasible[d, i]]
            span = f"{ok.min():.4g} to {ok.max():.4g} ({ok.size} of {m.kc.size})" if ok.size \
                else "none"
            t.add_row(str(dl), f"{tsv:.4g}", span, f"{m.pass_rate[d, i].max():.4g}")
    out_console.print(t)
    if out_path is not None:
        out_console.print(f"wrote {out_path / 'map.json'}, map.csv, map.png", soft_wrap=True)
