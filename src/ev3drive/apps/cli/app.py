"""The typer application and the conventions every command shares.

Commands live in their own modules (``sim_cmd``, ``ident_cmd``, ``design_cmd``, ...) and register
themselves on :data:`app` when imported. They are thin shells over the public API: parse options,
call the library, print a rich table or ``--json``.

The conventions, kept here once for every command:

* **Streams.** Results (tables, JSON, the summary of what was computed, the files written) go to
  stdout (:data:`out_console`, :func:`print_json`); progress and notes go to stderr
  (:data:`err_console`, :func:`progress`, :func:`note`). ``ev3drive design > d.txt`` holds the
  table, ``--json`` stdout is JSON only.
* **Progress.** On a terminal a transient bar; when stderr is a file or a pipe, one line per stage
  (``[3/9] design``), so a piped run shows where it is. Reading a long file (a log of a few MB)
  shows how far it is on a terminal only (:func:`read_progress`).
* **Exit codes.** 0 done; 1 a spec failed (``verify``, ``workshop``); 2 bad input (an
  :class:`~ev3drive.errors.Ev3DriveError` or an option typer refuses), one line ``error: ...``;
  3 an unexpected exception, one line naming its type and a pointer to ``--debug``; 130 after
  Ctrl-C (SIGINT) and 143 after SIGTERM, with a line; 141 when stdout was closed (``| head``);
  74 when the output could not be written (a full disk or device), with a line.
* **Repeated options.** A single-valued option given twice (``--kc 3 --Kc 5``) is refused; an
  option documented as repeatable (``--log``) is read in full.
* **Dependent options.** An option that only makes sense with another (``--sweep-vm`` with
  ``--sweep``) is refused without it, naming both (:mod:`.requires`), never ignored.
* **Encodings.** A stream that cannot encode the tables' characters (``PYTHONIOENCODING=ascii``)
  gets their ASCII spellings (:func:`plain_text_fallback`).
* **Markup.** Text that comes from the user or the data is escaped before rich prints it, so a
  note quoting ``[numCOLd,denCOLd]`` keeps its brackets; the ``error:`` line bypasses rich.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import os
import re
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import click
import typer
import typer.main
from rich.console import Console
from rich.markup import escape
from typer.core import TyperGroup

from ev3drive.errors import Ev3DriveError, ParameterError

try:  # typer >= 0.26 vendors click; before, its errors are click's own
    from typer import TyperException as _CliError
except ImportError:  # pragma: no cover - older typer
    from click import ClickException as _CliError

__all__ = ["app", "err_console", "out_console", "handle_errors", "print_json", "note",
           "progress", "status", "escape", "Interrupted", "EXIT_BAD_INPUT", "EXIT_UNEXPECTED",
           "EXIT_OUTPUT_FAILED", "DEBUG_ENV", "plain_text_fallback", "print_error",
           "refuse_repeated_options"]

#: Exit code of bad input (an :class:`Ev3DriveError` or a refused option).
EXIT_BAD_INPUT = 2
#: Exit code of an unexpected exception (a bug, or an input nobody foresaw).
EXIT_UNEXPECTED = 3
#: Environment variable that turns ``--debug`` on (any value but "", "0", "false", "no").
DEBUG_ENV = "EV3DRIVE_DEBUG"
_EXIT_BROKEN_PIPE = 128 + 13  # what a shell reports for a process killed by SIGPIPE



class _Console(Console):
    """rich's Console, but a closed pipe is reported like any other (exit 141, not rich's 1,
    which here means "a spec failed")."""

    def on_broken_pipe(self) -> None:
        raise BrokenPipeError


#: Human-facing progress, notes and errors (stderr).
err_console = _Console(stderr=True)
#: Results: tables and the summary of what was computed (stdout).
out_console = _Console()

F = TypeVar("F", bound=Callable[..., Any])


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived while a command ran.

    A :class:`BaseException` like :class:`KeyboardInterrupt`, so ``except Exception`` blocks do
    not swallow it and :func:`ev3drive.io.output.staged_output` removes its staging folder.

    Parameters
    ----------
    signum : int
        The signal number.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class _State:
    debug = False


def _debug_from_env() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


@contextlib.contextmanager
def _interrupts_raise() -> Iterator[None]:
    """Make SIGINT and SIGTERM raise :class:`Interrupted` for the duration of a command.

    Python's default SIGTERM kills the process without unwinding, so a staging folder would
    stay; raising instead lets every ``finally`` and ``staged_output`` clean up. Signal handlers
    can only be set in the main thread; elsewhere (a test runner's worker) nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def print_error(text: str) -> None:
    """Print ``error: text`` on stderr as one line.

    Written directly, not through rich: nothing to escape, no wrapping at 80 columns in a pipe,
    and a signal that interrupted a rich print cannot make rich repeat its half-flushed buffer.
    """
    err = sys.stderr
    tty = getattr(err, "isatty", lambda: False)() and "NO_COLOR" not in os.environ
    err.write(("\x1b[1;31merror:\x1b[0m " if tty else "error: ") + text + "\n")
    err.flush()


#: Exit code when the output could not be written (a full disk or device; sysexits' EX_IOERR).
EXIT_OUTPUT_FAILED = 74
_DEVICE_ERRNOS = frozenset({errno.ENOSPC, errno.EIO, errno.EFBIG,
                            getattr(errno, "EDQUOT", errno.ENOSPC)})


def _silence_stdout() -> None:
    """Point stdout at the null device: the interpreter's exit would fail flushing it again."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    with contextlib.suppress(Exception):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives until the process ends


#: What the tables and notes print that a plain ASCII stream cannot: their ASCII spellings (one
#: character where a table measured one: rich's ellipsis and rules).
_ASCII = {"\u2026": ".", "\u00b1": "+/-", "\u00b5": "u", "\u2014": "-", "\u2013": "-",
          "\u2264": "<=", "\u2265": ">=", "\u00d7": "x", "\u00b0": " deg", "\u2212": "-",
          "\u2192": "->", "\u2190": "<-", "\u2713": "ok", "\u2717": "x", "\u03c4": "tau",
          "\u03b8": "theta", "\u0394": "d", "\u2248": "~", "\u221e": "inf",
          "\u00b2": "^2", "\u00b7": "*", "\u2500": "-", "\u2502": "|", "\u2501": "-",
          "\u2503": "|", "\u00a0": " "}


def _to_ascii(err: UnicodeError) -> tuple[str, int]:
    if not isinstance(err, UnicodeEncodeError):
        raise err
    bad = err.object[err.start:err.end]
    return "".join(_ASCII.get(ch, "?") for ch in bad), err.end


def plain_text_fallback() -> None:
    """Let stdout and stderr write what their encoding cannot hold in ASCII spellings.

    A stream opened with ``PYTHONIOENCODING=ascii`` (or a C locale) failed on the first
    ellipsis in a table, after the work was done; now ``\u2026`` prints as ``.``, ``\u00b1``
    as ``+/-`` and anything else unknown as ``?``.
    """
    import codecs

    try:
        codecs.lookup_error("ev3drive-ascii")
    except LookupError:
        codecs.register_error("ev3drive-ascii", _to_ascii)
    for stream in (sys.stdout, sys.stderr):
        encoding = getattr(stream, "encoding", None) or "utf-8"
        try:
            "\u2026\u00b1\u2500".encode(encoding)
        except (UnicodeEncodeError, LookupError):
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stream.reconfigure(errors="ev3drive-ascii")  # type: ignore[union-attr]


def _stderr_is_terminal() -> bool:
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def read_progress(name: str, done: int, total: int) -> None:
    """Show how far the reading of a long file is, on one line of stderr that the next update
    overwrites and the last one clears (the hook of
    :func:`ev3drive.io.files.set_read_progress`, set only when stderr is a terminal: never on
    stdout, nothing in a pipe or a file)."""
    err = sys.stderr
    if done >= total:
        err.write("\r\x1b[K")
    else:
        shown = name if len(name) <= 40 else "..." + name[-37:]
        err.write(f"\rreading {shown}: {done / 2**20:.0f} of {total / 2**20:.0f} MB "
                  f"({100 * done / total:.0f} %)")
    err.flush()


def _usage_hint(exc: BaseException) -> str:
    ctx = getattr(exc, "ctx", None)
    if ctx is None or type(exc).__name__ == "BadParameter":
        return ""
    return f" (see '{ctx.command_path} --help')"


def run_guarded(body: Callable[[], Any]) -> int:
    """Run ``body`` under the CLI's error convention and return the exit code.

    Parameters
    ----------
    body : callable
        Parses the command line and runs the command.

    Returns
    -------
    int
        The exit code (see the module docstring).
    """
    exc: BaseException
    try:
        with _interrupts_raise():
            body()
        return 0
    except typer.Exit as e:
        return e.exit_code
    except _CliError as e:  # typer refused an option: it names the option and the value
        if type(e).__name__ == "NoArgsIsHelpError":  # the help is already printed
            return EXIT_BAD_INPUT
        # click lists choices on indented lines: one line here
        print_error(re.sub(r"\s*\n\s*", " ", e.format_message()) + _usage_hint(e))
        return e.exit_code
    except Ev3DriveError as e:
        exc = e
        code, line = EXIT_BAD_INPUT, str(e)
    except Interrupted as e:
        exc = e
        code = 128 + e.signum
        line = f"interrupted by {e}; unfinished output was discarded"
    except KeyboardInterrupt as e:
        exc = e
        code, line = 128 + signal.SIGINT, "interrupted; unfinished output was discarded"
    except BrokenPipeError:
        # the reader went away (`ev3drive design | head`): nothing left to say to it
        _silence_stdout()
        return _EXIT_BROKEN_PIPE
    except OSError as e:
        if e.errno not in _DEVICE_ERRNOS:
            exc = e
            code = EXIT_UNEXPECTED
            line = (f"unexpected {type(e).__name__}: {' '.join(str(e).split())}"
                    + ("" if _State.debug else " (run with --debug for the trace)"))
        else:  # a full disk or a failing device: the output could not be written
            exc = e
            code = EXIT_OUTPUT_FAILED
            where = e.filename if e.filename else "the output"
            line = f"cannot write {where}: {e.strerror}"
            _silence_stdout()
    except Exception as e:
        exc = e
        code = EXIT_UNEXPECTED
        msg = " ".join(str(e).split())
        line = (f"unexpected {type(e).__name__}{': ' + msg if msg else ''}"
                + ("" if _State.debug else " (run with --debug for the trace)"))
    if _State.debug:
        traceback.print_exception(exc, file=sys.stderr)
    print_error(line)
    return code


#: Every command: the module that defines it (imported only when the command runs or shows its
#: own help, so ``ev3drive --help`` loads no numpy, scipy or matplotlib) and the one line the
#: group's help lists (``tests/test_cli_startup.py`` checks it is the command's own first line).
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("sim_cmd", "Run the detailed robot (the lab's Simulink model) and write CSV, "
                 "sidecar JSON and figures."),
    "identify": ("ident_cmd", "Identify G(s) = Km/(s(Tm s+1)) of both drive motors: by hand, "
                 "automatically, or across operating conditions."),
    "design": ("design_cmd", "Certify proportional feedback Kc over a (Km, Tm) box (handout "
               "3.2) and report it."),
    "analyze": ("design_cmd", "Print the symbolic derivations (formulas, LaTeX) and write their "
                "figures."),
    "compare-designs": ("compare_cmd", "Put designs side by side: the box certificate, the "
                        "detailed robot's verdicts and the responses."),
    "verify": ("verify_cmd", "Run a controller on the detailed nonlinear robot and check the "
               "three specs (or certify it over a robot population)."),
    "map": ("map_cmd", "Pass rate of Kc feedback over Kc x Ts x delay on the same random "
            "robots, as a heat map."),
    "grade": ("grade_cmd", "Grade every submission of FOLDER under the instructor's "
              "conditions: the controller graded, each spec's verdict and margin over the same "
              "hidden-seed robots, the box certificate, feedback, marks and copies flagged."),
    "check": ("check_cmd", "Check a results file's digest and rerun what it claims, naming "
              "every number that does not reproduce."),
    "calibrate": ("calibrate_cmd", "Fit the detailed robot's motor parameters to a real log, "
                  "driving the simulator with the log's own commands and time stamps, and "
                  "write them as a parameter file."),
    "fidelity": ("fidelity_cmd", "Replay a real log's commands on the simulator and report "
                 "the fit figure of angle and speed, per segment, and what the model misses."),
    "export": ("export_cmd", "Write a self-contained program set for the brick (Pybricks, "
               "ev3dev2 Python or C)."),
    "workshop": ("workshop_cmd", "Run the whole lab on the built-in robot: identification to "
                 "report, everything under OUT."),
    "report": ("report_cmd", "Rebuild the report (HTML and PDF) from a workshop's results.json "
               "without rerunning the lab."),
    "studio": ("studio_cmd", "Serve the interactive design studio on 127.0.0.1."),
    "brick": ("brick_cmd", "The EV3 over SSH (ev3dev): check it, identify on it, run and "
              "verify the lab's controller; every run kept in the lab."),
    "lab": ("lab_cmd", "Your lab: one folder (lab.toml) that every command reads; start it, "
            "show it, set a choice."),
}


def _repeats(cmd: click.Command, args: Sequence[str]) -> list[tuple[click.Option, list[str]]]:
    """The single-valued options of ``cmd`` that ``args`` gives more than once, with values.

    Options declared ``multiple`` (``--log A --log B``) and counters are not single-valued.
    """
    by_name: dict[str, click.Option] = {}
    for param in cmd.params:
        # by its kind, not its class: typer builds its commands on a click of its own
        if getattr(param, "param_type_name", None) == "option":
            for name in (*param.opts, *param.secondary_opts):
                by_name[name] = param  # type: ignore[assignment]
    seen: dict[str, tuple[click.Option, list[str]]] = {}
    i = 0
    while i < len(args):
        word = args[i]
        i += 1
        if word == "--":
            break
        if not word.startswith("-") or word == "-":
            continue
        name, eq, value = word.partition("=")
        param = by_name.get(name)
        if param is None:
            continue  # an argument, or an unknown option click will refuse
        takes_value = not param.is_flag and not param.count
        if takes_value and not eq:
            value = args[i] if i < len(args) else ""
            i += max(1, param.nargs)
        shown = value if takes_value else name
        if param.multiple or param.count:
            continue
        seen.setdefault(param.name or name, (param, []))[1].append(shown)
    return [(param, values) for param, values in seen.values() if len(values) > 1]


def refuse_repeated_options(cmd: click.Command) -> None:
    """Make ``cmd`` (and the commands of a group) refuse a single-valued option given twice.

    click keeps the last value silently (``--kc 3 --Kc 5`` ran with 5); a user who typed both
    meant something the command cannot know. Options declared ``multiple`` (``--log``) are
    read in full.
    """
    if getattr(cmd, "_ev3drive_repeats_checked", False):
        return
    original = cmd.parse_args

    def parse_args(ctx: click.Context, args: list[str]) -> list[str]:
        bad = _repeats(cmd, args)
        if bad:
            param, values = bad[0]
            raise Ev3DriveError(f"{'/'.join(param.opts)} given {len(values)} times "
                                f"({', '.join(values)}): give it once")
        rest = original(ctx, args)
        from ev3drive.apps.cli.requires import refuse_orphans

        refuse_orphans(cmd, ctx)  # an option that needs another, given without it
        return rest

    cmd.parse_args = parse_args  # type: ignore[method-assign]
    cmd._ev3drive_repeats_checked = True  # type: ignore[attr-defined]
    for sub in getattr(cmd, "commands", {}).values():
        refuse_repeated_options(sub)


class _Listed(click.Command):
    """A command as the group's help lists it: its name and one line, nothing imported."""


class Ev3DriveGroup(TyperGroup):
    """The ``ev3drive`` command group: typer's, with :func:`run_guarded` around every run.

    typer's own ``main`` turns ``KeyboardInterrupt`` into a silent exit 130 and prints usage
    errors in a box that rich wraps at the terminal width; here every failure becomes one line.
    Commands are loaded lazily (:data:`COMMANDS`): the group's help lists them from the table,
    and running one (or asking for its help) imports its module and builds it then.
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        """The commands in :data:`COMMANDS` order, then any registered elsewhere."""
        return list(COMMANDS) + [n for n in self.commands if n not in COMMANDS]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        """The built command if loaded, else a listing stand-in (see :meth:`resolve_command`)."""
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        if cmd_name in COMMANDS:
            line = COMMANDS[cmd_name][1]
            return _Listed(cmd_name, help=line, short_help=line)
        return None

    def resolve_command(self, ctx: click.Context, args: list[str]
                        ) -> tuple[str | None, click.Command | None, list[str]]:
        """Resolve as click does, then load the real command behind a stand-in."""
        name, cmd, rest = super().resolve_command(ctx, args)
        if isinstance(cmd, _Listed) and name is not None:
            cmd = self.load(name)
        if cmd is not None:  # built here or by typer with the group (already imported)
            refuse_repeated_options(cmd)
        return name, cmd, rest

    def load(self, name: str) -> click.Command:
        """Import the module of command ``name`` and build its click command."""
        from ev3drive._scipy_ext import light_blas_import

        light_blas_import()  # numba's BLAS check without importing the package scipy.linalg
        importlib.import_module(f"ev3drive.apps.cli.{COMMANDS[name][0]}")
        for info in app.registered_commands:
            cmd_name = info.name or (info.callback.__name__ if info.callback else None)
            if cmd_name and cmd_name not in self.commands:
                self.commands[cmd_name] = typer.main.get_command_from_info(
                    info, pretty_exceptions_short=False, rich_markup_mode="rich")
        for group in app.registered_groups:  # a command with subcommands (``lab``)
            name_g = group.name or (group.typer_instance.info.name if group.typer_instance
                                    else None)
            if name_g and name_g not in self.commands:
                self.commands[name_g] = typer.main.get_group_from_info(
                    group, pretty_exceptions_short=False, suggest_commands=True,
                    rich_markup_mode="rich")
        return self.commands[name]

    def _in_users_words(self, exc: ParameterError, argv: list[str]) -> ParameterError:
        """``exc`` named by the option of the command that ran (:mod:`.words`)."""
        from ev3drive.apps.cli.words import in_users_words

        words = [w for w in argv if not w.startswith("-")]
        if not words or words[0] not in COMMANDS:
            return exc
        cmd: click.Command = self.load(words[0])
        rest = argv[argv.index(words[0]) + 1:]
        subs = getattr(cmd, "commands", None) or {}
        if len(words) > 1 and words[1] in subs:
            cmd = subs[words[1]]
            rest = rest[rest.index(words[1]) + 1:]
        return in_users_words(exc, cmd.params, rest)

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        """Run the command line ``args`` (default ``sys.argv[1:]``) and exit with its code."""
        argv = list(sys.argv[1:] if args is None else args)
        _State.debug = _debug_from_env()
        plain_text_fallback()

        def body() -> None:
            from ev3drive.io.files import set_max_file_mb, set_read_progress
            from ev3drive.sim.bounds import set_max_steps

            set_max_file_mb(None)  # --max-file-mb holds for the command that gave it, only
            set_max_steps(None)  # and --max-steps
            set_read_progress(read_progress if _stderr_is_terminal() else None)
            with self.make_context(prog_name or "ev3drive", argv, **extra) as ctx:
                try:
                    self.invoke(ctx)
                except ParameterError as exc:
                    raise self._in_users_words(exc, argv) from None
            sys.stdout.flush()  # a full or failing device is this command's error, not exit's

        code = run_guarded(body)
        if standalone_mode:
            sys.exit(code)
        return code


app = typer.Typer(
    name="ev3drive",
    cls=Ev3DriveGroup,
    help="EV3 drive-wheel modelling and control: simulate, identify, design, verify, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version() -> str:
    import importlib.metadata  # 30-60 ms: only for --version

    try:
        return importlib.metadata.version("ev3drive")
    except importlib.metadata.PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
        return "unknown (not installed)"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"ev3drive {_version()}")
        raise typer.Exit(0)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Print the full trace of an unexpected "
                               f"error (also: environment {DEBUG_ENV}=1)."),
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                 help="Print the version and exit."),
) -> None:
    """EV3 drive-wheel modelling and control: simulate, identify, design, verify, report."""
    if debug:
        _State.debug = True


def handle_errors(func: F) -> F:
    """Mark a command as following the CLI's error convention.

    The work is done once, by :class:`Ev3DriveGroup` around every command (exit 2 for
    :class:`Ev3DriveError`, 3 for anything unexpected, 130/143 on interruption); the decorator
    stays so a command's module says which convention it follows.
    """
    return func


def print_json(data: Any) -> None:
    """Print ``data`` as canonical JSON on stdout (for scripts; see
    :func:`ev3drive.encoding.dumps`)."""
    from ev3drive.encoding import dumps  # numpy: only when a command prints JSON

    sys.stdout.write(dumps(data))


def note(text: str) -> None:
    """Print a note (not a result) on stderr, dimmed; ``text`` is printed as is (no markup)."""
    err_console.print(f"[dim]{escape(text)}[/]", soft_wrap=True, highlight=False)


@contextlib.contextmanager
def progress(description: str, total: int) -> Iterator[Callable[..., None]]:
    """Show the progress of a multi-stage computation on stderr.

    Parameters
    ----------
    description : str
        What runs (shown until the first update).
    total : int
        Number of stages.

    Yields
    ------
    callable
        ``update(done, text, *, total=None, step=None)``: ``done`` stages finished, ``text`` what
        runs now. On a terminal it moves a transient bar; otherwise it prints one line
        ``[step/total] text`` (``step`` defaults to ``done``; a stage that is starting passes
        ``step=done + 1``).
    """
    if err_console.is_terminal:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        cols = (TextColumn("{task.description}"), BarColumn(),
                TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn())
        with Progress(*cols, console=err_console, transient=True) as bar:
            task = bar.add_task(escape(description), total=total)

            def update_bar(done: int, text: str, *, total: int | None = None,
                           step: int | None = None) -> None:
                bar.update(task, completed=done, total=total, description=escape(text))

            yield update_bar
        return
    state = {"total": total}

    def update_line(done: int, text: str, *, total: int | None = None,
                    step: int | None = None) -> None:
        if total is not None:
            state["total"] = total
        err_console.print(f"[{done if step is None else step}/{state['total']}] {text}",
                          markup=False, highlight=False, soft_wrap=True)

    yield update_line


@contextlib.contextmanager
def status(text: str) -> Iterator[None]:
    """A one-stage computation: a spinner on a terminal, else one line ``text...`` on stderr."""
    if err_console.is_terminal:
        with err_console.status(escape(text)):
            yield
        return
    err_console.print(f"{text}...", markup=False, highlight=False, soft_wrap=True)
    yield
