"""``ev3drive brick``: the EV3 over SSH: check it, identify on it, run and verify a controller.

Every command but ``check`` works in a lab (``--lab``, or the current folder) and keeps each
run under ``runs/<index>/`` (:mod:`ev3drive.brick.runs`). The programs are ``ev3drive export
--target ev3dev``'s, built by that command from the lab's resolution; the identification is
``ev3drive identify --log``'s, the verdict ``ev3drive verify --log``'s.

Exit codes: 0 ok; 1 a check or spec failed, or the link failed (a partial log is kept); 2 bad
input, an unknown or changed host key, a refused log-in; 3 unexpected.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from ev3drive.apps.cli.app import (
    app,
    escape,
    handle_errors,
    note,
    out_console,
    print_error,
    print_json,
)
from ev3drive.apps.cli.export_cmd import RefKind
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt, number
from ev3drive.errors import ParameterError

brick_app = typer.Typer(name="brick", help="The EV3 over SSH (ev3dev): check it, identify on "
                        "it, run and verify the lab's controller; every run kept in the lab.",
                        no_args_is_help=True)
app.add_typer(brick_app)

Opt = typer.Option
HostOpt = Annotated[str, Opt("--host", help="[USER@]HOST of the brick (user robot unless "
                             "given).")]
PortOpt = Annotated[int, Opt("--port", help="SSH port of the brick.")]
IdentityOpt = Annotated[list[Path] | None, Opt("--identity", "-i", metavar="KEY", help="Private "
                        "key to log in with (repeatable). (default: your SSH configuration's "
                        "keys and agent)")]
KnownHostsOpt = Annotated[Path | None, Opt("--known-hosts", help="The known_hosts file the "
                          "brick's host key is checked against (and an accepted key written "
                          "to). (default ~/.ssh/known_hosts)")]
AcceptOpt = Annotated[str | None, Opt("--accept-host-key", metavar="FINGERPRINT", help="Trust "
                      "an unknown host key with this SHA256 fingerprint without asking "
                      "(check it on the brick first).")]
PasswordStdinOpt = Annotated[bool, Opt("--password-stdin", help="Read the password from the "
                             "first line of standard input. (default: a prompt on a terminal "
                             "when the brick asks for one; never on the command line)")]
JsonOpt = Annotated[bool, Opt("--json", help="Print the result as JSON on stdout.")]
DurationOpt = Annotated[float | None, Opt("--duration", parser=number, help="Length of the run "
                        "on the brick, s, as export's --duration. (default: export's)")]
DEFAULT_HOST = "robot@ev3dev.local"


def _link(host: str, port: int, identity: list[Path] | None, known_hosts: Path | None,
          accept: str | None, password_stdin: bool) -> Any:
    from ev3drive.brick.link import Credentials, HostKeyPolicy, LinkOptions, parse_target

    target = parse_target(host, port)
    for p in identity or []:
        if not p.is_file():
            raise ParameterError("--identity", str(p), "no such file")
    if known_hosts is not None and (known_hosts.is_dir() or not known_hosts.parent.is_dir()):
        # a missing file is an empty one (an accepted key creates it), a folder is not
        raise ParameterError("--known-hosts", str(known_hosts),
                             "is a folder" if known_hosts.is_dir() else "its folder does not "
                             "exist")
    if accept is not None and not accept.startswith("SHA256:"):
        raise ParameterError("--accept-host-key", accept, "must be a SHA256 fingerprint as ssh "
                             "shows it (SHA256:...)")
    tty = sys.stdin.isatty()
    cache: list[str | None] = []

    def password() -> str | None:
        if not cache:
            if password_stdin:
                line = sys.stdin.readline()
                cache.append(line.rstrip("\r\n") if line else None)
            elif tty:
                import getpass

                cache.append(getpass.getpass(f"{target}'s password: "))
            else:
                cache.append(None)
        return cache[0]

    def ask(question: str) -> bool:
        return typer.confirm(question, default=False, err=True)

    return LinkOptions(target, HostKeyPolicy(known_hosts or Path.home() / ".ssh" / "known_hosts",
                                             accept, ask if tty and not password_stdin else None),
                       Credentials(tuple(identity or ()), password))


@contextlib.contextmanager
def _link_errors() -> Any:
    """A link that fails is exit 1 with its one line (bad input and refusals stay exit 2)."""
    from ev3drive.brick.link import BrickLinkError

    try:
        yield
    except BrickLinkError as exc:
        print_error(str(exc))
        raise typer.Exit(code=1) from None


def _lab(lab: Path | None) -> Any:
    from ev3drive.lab import find_lab

    state = find_lab(lab)
    if state is None:
        raise ParameterError("--lab", None, "the brick commands keep every run in a lab: give "
                             "--lab DIR, or start one (ev3drive lab init DIR)")
    return state


def _sub(args: list[str], *, quiet: bool, max_file_mb: float | None) -> None:
    """Run another ev3drive command in this process, under the CLI's error convention (its
    results on stderr when ``quiet``); exit with its code when it fails. The user's
    ``--max-file-mb`` goes on to it: each command starts from the default limit, so without it
    the command started here would read the files the user allowed with the default's."""
    group: Any = typer.main.get_group(app)
    if max_file_mb is not None:
        args = [*args, "--max-file-mb", repr(max_file_mb)]
    sink = contextlib.redirect_stdout(sys.stderr) if quiet else contextlib.nullcontext()
    with sink:
        code = group.main(args, standalone_mode=False)
    if code:
        raise typer.Exit(code=code)


def _duration(duration: float | None) -> list[str]:
    if duration is not None and not 0 < duration < float("inf"):
        raise ParameterError("--duration", duration, "must be a positive number of seconds")
    return [] if duration is None else ["--duration", repr(duration)]


def _motor_port(option: str, port: str) -> str:
    if port.upper() not in ("A", "B", "C", "D"):
        raise ParameterError(option, port, "must be an output port of the brick: A, B, C or D")
    return port.upper()


def _said(line: str) -> None:
    if line.strip():
        note(f"brick: {line}")


def _deploy(state: Any, run: Path, program: str, log_name: str, link: Any,
            export_args: list[str], what: str, index: int, max_file_mb: float | None) -> Any:
    """Export the lab's programs into the run, run ``program`` on the brick, keep everything."""
    from ev3drive.brick.link import BRICK_DIR, BrickLinkLost, brick_info, run_program
    from ev3drive.brick.runs import write_run
    from ev3drive.export import MANIFEST
    from ev3drive.io.output import write_json
    from ev3drive.lab import resolve

    prog_dir = run / "program"
    try:
        _sub(["export", "--target", "ev3dev", "--lab", str(state.root), "--out", str(prog_dir),
              *export_args], quiet=True, max_file_mb=max_file_mb)
        sources = resolve(lab=state, use_cwd_lab=False).to_dict()
        shutil.copy(prog_dir / MANIFEST, run / MANIFEST)  # beside the log: verify --log finds it
        info = brick_info(link)
    except BaseException:
        shutil.rmtree(run)  # nothing ran on the brick: the index is free again
        raise
    write_json(run / "brick.json", info.to_dict())
    note(f"run {index}: {program} on {info.target} ({info.kernel}), kept in {run}")
    log = run / log_name
    try:
        res = run_program(link, [prog_dir / program, prog_dir / MANIFEST], program, log,
                          remote_dir=f"{BRICK_DIR}/runs/{index}", say=_said)
    except BrickLinkLost as lost:
        write_run(run, index=index, what=what, brick=info.to_dict(),
                  program=prog_dir / program, log=lost.partial, rows=lost.rows, end="",
                  exit_status=None, said=[], resolution=sources, failure=str(lost))
        raise
    end = next((ln.split(":", 1)[1].strip() for ln in reversed(log.read_text().splitlines())
                if ln.startswith("# end:")), "")
    write_run(run, index=index, what=what, brick=info.to_dict(), program=prog_dir / program,
              log=log, rows=res.rows, end=end, exit_status=res.exit_status, said=list(res.said),
              resolution=sources)
    if res.stderr is not None:
        note(f"the program wrote more than its log on stderr: {res.stderr}")
    return res, end


@brick_app.command("check")
@handle_errors
def check_cmd(host: HostOpt = DEFAULT_HOST, port: PortOpt = 22, identity: IdentityOpt = None,
              known_hosts: KnownHostsOpt = None, accept_host_key: AcceptOpt = None,
              password_stdin: PasswordStdinOpt = False,
              left_port: Annotated[str, Opt("--left-port", help="Port of the left motor.")
                                   ] = "B",
              right_port: Annotated[str, Opt("--right-port", help="Port of the right motor.")
                                    ] = "C",
              json_out: JsonOpt = False) -> None:
    """Check the brick: reachable, ev3dev version, motors on which ports, battery voltage.

    Exits 1 when it is not ev3dev, has no python3, or lacks a drive motor."""
    from ev3drive.brick.link import brick_info

    want = (_motor_port("--left-port", left_port), _motor_port("--right-port", right_port))
    link = _link(host, port, identity, known_hosts, accept_host_key, password_stdin)
    with _link_errors():
        info = brick_info(link)
    problems = ([] if info.ev3dev else [f"kernel {info.kernel} is not ev3dev's"]) + (
        [] if info.python3 else ["no /usr/bin/python3"]) + [
        f"no tacho motor on port {p}" for p in want if p not in info.motors]
    if json_out:
        print_json({"kind": "ev3drive.brick.check", **info.to_dict(), "problems": problems,
                    "passed": not problems})
    else:
        from rich.table import Table

        t = Table(title=escape(f"{info.target}"))
        t.add_column("what")
        t.add_column("found")
        for k, v in (("host key", info.host_key), ("ev3dev", info.kernel),
                     ("python3", "yes" if info.python3 else "no"),
                     ("motors", ", ".join(f"{p}: {d}" for p, d in info.motors.items())
                      or "none"),
                     ("battery", "no reading" if info.battery_v is None
                      else f"{info.battery_v:.2f} V")):
            t.add_row(k, escape(v))
        out_console.print(t)
        out_console.print("check: " + ("[green]PASS[/]" if not problems else
                                       "[red]FAIL[/] " + escape("; ".join(problems))))
    if problems:
        raise typer.Exit(code=1)


@brick_app.command("identify")
@handle_errors
def identify_cmd(host: HostOpt = DEFAULT_HOST, port: PortOpt = 22, identity: IdentityOpt = None,
                 known_hosts: KnownHostsOpt = None, accept_host_key: AcceptOpt = None,
                 password_stdin: PasswordStdinOpt = False, lab: LabOpt = None,
                 duration: DurationOpt = None,
                 max_file_mb: MaxFileMbOpt = None) -> None:
    """Identify G(s) on the brick and record the model in the lab.

    Deploys the lab's identification test, runs it, fetches its CSV and identifies G(s) from
    it as `identify --log` does."""
    from ev3drive.brick.runs import new_run

    # the options first, then the lab: a refusal names what the user wrote
    link = _link(host, port, identity, known_hosts, accept_host_key, password_stdin)
    args = _duration(duration)
    state = _lab(lab)
    index, run = new_run(state.root)
    with _link_errors():
        _deploy(state, run, "ident_test.py", "ident.csv", link, args, "identify", index,
                max_file_mb)
    _sub(["identify", "--log", str(run / "ident.csv"), "--lab", str(state.root), "--out",
          str(run / "identify")], quiet=False, max_file_mb=max_file_mb)


@brick_app.command("run")
@handle_errors
def run_cmd(host: HostOpt = DEFAULT_HOST, port: PortOpt = 22, identity: IdentityOpt = None,
            known_hosts: KnownHostsOpt = None, accept_host_key: AcceptOpt = None,
            password_stdin: PasswordStdinOpt = False, lab: LabOpt = None,
            reference: Annotated[RefKind | None, Opt("--reference", help="triangle, "
                                 "triangle-hold (verify's run: all three specs judged) or "
                                 "ramp, as export's --reference. (default: the lab's, else "
                                 "triangle)")] = None,
            duration: DurationOpt = None, json_out: JsonOpt = False,
            max_file_mb: MaxFileMbOpt = None) -> None:
    """Run the lab's controller on the brick and fetch its loop log into the lab.

    Deploys the lab's control loop, runs the reference and brings back the log with the loop
    times the brick measured (runs/N/control.csv)."""
    from ev3drive.brick.runs import new_run
    from ev3drive.export.runlog import loop_timing, read_control_log, read_manifest

    link = _link(host, port, identity, known_hosts, accept_host_key, password_stdin)
    args = ([] if reference is None else ["--reference", reference.value]) + _duration(duration)
    state = _lab(lab)
    index, run = new_run(state.root)
    with _link_errors():
        res, end = _deploy(state, run, "control_loop.py", "control.csv", link, args, "run",
                           index, max_file_mb)
    # a program that stops before its first sample (a flat battery) has no loop times
    timing = (loop_timing(read_control_log(res.log), read_manifest(run / "export.json").ts_s)
              if res.rows else None)
    if json_out:
        print_json({"kind": "ev3drive.brick.run", "run": index, "folder": str(run),
                    "log": str(res.log), "rows": res.rows, "end": end,
                    "exit_status": res.exit_status,
                    "timing": None if timing is None else timing.to_dict()})
    else:
        out_console.print(escape(f"run {index}: {res.rows} samples in {res.log}"),
                          highlight=False)
        out_console.print(escape(f"timing: {'no samples' if timing is None else timing.text()}"),
                          highlight=False)
        out_console.print(escape(f"end: {end or 'no end line'}"), highlight=False)
        typer.echo(str(res.log))
    if res.exit_status != 0:
        raise typer.Exit(code=1)


@brick_app.command("verify")
@handle_errors
def verify_cmd(lab: LabOpt = None,
               run: Annotated[int | None, Opt("--run", help="The run to judge (its index under "
                              "runs/). (default: the newest `brick run`)")] = None,
               figures: Annotated[bool, Opt("--figures/--no-figures", help="Draw the real run "
                                  "beside the simulated one (the run's beside.png).")] = True,
               json_out: JsonOpt = False,
               max_file_mb: MaxFileMbOpt = None) -> None:
    """Judge a run on the brick, beside the simulation of the same controller.

    The judge is `verify --log`'s; the verdict goes into the run's verify/, the figure of the
    real run beside the simulated one into its beside.png. Exits 1 when a spec fails."""
    from ev3drive.apps.cli.verify_log import verify_log
    from ev3drive.brick.runs import latest_run, refuse_live_verdict, run_dir
    from ev3drive.lab import resolve

    if run is not None and run < 1:
        raise ParameterError("--run", run, "must be a run's index, 1 or more")
    state = _lab(lab)
    d = latest_run(state.root, "run") if run is None else run_dir(state.root, run)
    refuse_live_verdict(d)
    log = d / "control.csv"
    if not log.is_file():
        partial = sorted(d.glob("*.partial.csv"))
        if not partial:
            raise ParameterError("--run", d.name, "holds no control log (an identify run?)")
        log = partial[0]
        note(f"judging the partial log {log} (the link went during the run)")
    config = resolve(lab=state, config={}).config
    if figures:
        from ev3drive.brick.beside import draw_beside
        from ev3drive.lab.runs import BESIDE_FIGURE, REPORT_FIGURE

        drawn = draw_beside(log, d / "export.json", config, d / BESIDE_FIGURE,
                            d / REPORT_FIGURE)
        note(f"figure: {drawn}")
    verify_log(log, export=d / "export.json", config=config, json_out=json_out,
               out_path=d / "verify")
