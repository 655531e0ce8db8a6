"""``ev3drive studio``: the design studio, a live page served on this machine."""

from __future__ import annotations

import webbrowser
from typing import Annotated

import typer

from ev3drive.apps.cli.app import Interrupted, app, err_console, escape, handle_errors, out_console
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt, whole
from ev3drive.errors import Ev3DriveError

__all__ = ["studio_cmd"]

Opt = typer.Option
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


@app.command("studio")
@handle_errors
def studio_cmd(
    port: Annotated[int, Opt("--port", parser=whole(0, 65535), help="TCP port of the page, "
                             "0-65535 (0 picks a free one).")] = 8050,
    host: Annotated[str, Opt("--host", help="Address to bind. The default 127.0.0.1 keeps the "
                             "studio on this machine; it has no login, so bind another address "
                             "only on a network you trust.")] = "127.0.0.1",
    open_browser: Annotated[bool, Opt("--open/--no-open", help="Open the page in the default "
                                      "web browser.")] = False,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Serve the design studio: move Km, Tm, Km0, Tm0, To, Kc (%/deg), Ts (s), ThDotRef (deg/s),
    SqWaveFreq (Hz), battery (V) and mass (kg) and see every view update live.

    Views: Bode of L with margins, root locus with the current poles, step and triangle
    responses on G(s) and on the detailed robot, the command against +/-100 %, the XY path, the
    three specs (pass/fail and margin) on both models, the feasible Kc interval over a model
    box, and the identification test with an auto-fit. Designs save as TOML files that
    `ev3drive simulate --params FILE` reads. Everything is served locally: no internet needed.
    In a lab (--lab, or the current folder's) the page starts from the lab's identified model,
    box, chosen Kc and C_OL, and Save also records the design in lab.toml. Stop with Ctrl-C.
    """
    from ev3drive.apps.studio.server import make_server
    from ev3drive.apps.studio.views import warm_up
    from ev3drive.lab import find_lab

    state = find_lab(lab)
    in_lab = None
    if state is not None:
        from ev3drive.apps.studio.labstate import studio_lab

        in_lab = studio_lab(state)
    try:
        server = make_server(host, port, in_lab)
    except OSError as exc:
        raise Ev3DriveError(f"cannot serve on {host}:{port}: {exc.strerror or exc} "
                            "(is the port in use? try --port 0)") from None
    if host not in _LOOPBACK:
        err_console.print(f"[bold yellow]warning:[/] bound to {escape(host)}: anyone who can "
                          "reach this address can use the studio", soft_wrap=True)
    url = server.url
    # which model and controllers the page starts from, before the address
    if in_lab is not None:
        print_sources(in_lab.lines())
    else:
        from ev3drive.lab import resolve

        print_sources(resolve().lines(controllers="both"))
    err_console.print("loading the simulator...")
    warm_up()
    # the address is the command's result: stdout, flushed at once for a script waiting on it
    out_console.print(f"ev3drive studio at [bold]{escape(url)}[/]  (Ctrl-C stops it)",
                      soft_wrap=True)
    out_console.file.flush()
    if open_browser:
        webbrowser.open(url)
    try:
        server.serve_forever()
    except (KeyboardInterrupt, Interrupted):  # stopping a server is its normal end: exit 0
        err_console.print("studio stopped")
    finally:
        server.server_close()
