"""The SSH link to an EV3 running ev3dev: host keys, log-in, what the brick is, running a program.

Host keys are checked against the user's ``known_hosts`` before any credential is sent: the
server's key is fetched first (:func:`host_key`, no log-in), compared with the file, and a key
the file does not know is accepted only when the user says so (a question on a terminal, or
the fingerprint given beforehand); the accepted key is written to the file, as ssh does. The
log-in then runs against that file only. Keys come from ``--identity`` or the user's SSH
configuration and agent; a password only from a prompt or standard input, never from the
command line.

A program runs as ``python3 -u PROGRAM /dev/stderr``: the exported programs write their log to
the path given as their first argument, a row as it comes, so the log streams back over the
session's standard error while the program's own words (battery, countdown, how it ended)
arrive on standard output. What has arrived is on disk at every moment, so a link that goes
mid-run leaves the rows that came, kept under their own name.
"""

from __future__ import annotations

import asyncio
import contextlib
import posixpath
import re
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.brick._ssh import need_asyncssh
from ev3drive.errors import Ev3DriveError, ParameterError

__all__ = ["BRICK_DIR", "DEFAULT_TARGET", "BrickAuthError", "BrickInfo", "BrickLinkError",
           "BrickLinkLost", "Credentials", "HostKeyPolicy", "HostKeyRefused", "LinkOptions",
           "ProgramRun", "Target", "brick_info", "host_key", "known_host_status",
           "parse_target", "run_program"]

DEFAULT_TARGET = "robot@ev3dev.local"
#: Where ev3drive puts its programs on the brick (the robot user's home).
BRICK_DIR = "/home/robot/ev3drive"
_TIMEOUT_S = 15.0  # log-in and one command's round trip on a slow Wi-Fi dongle


class BrickLinkError(Exception):
    """The brick could not be reached, or the link failed (not bad input: exit 1)."""


class BrickLinkLost(BrickLinkError):
    """The link went while a program ran.

    Attributes
    ----------
    partial : Path
        The rows that arrived, kept under their own name.
    rows : int
        How many data rows it holds.
    rebooted : bool or None
        Whether the brick came back with a new boot id (None: it did not answer again).
    """

    def __init__(self, message: str, partial: Path, rows: int, rebooted: bool | None) -> None:
        super().__init__(message)
        self.partial = partial
        self.rows = rows
        self.rebooted = rebooted


class BrickAuthError(Ev3DriveError):
    """The brick refused the log-in (a wrong password or no accepted key: exit 2)."""


class HostKeyRefused(Ev3DriveError):
    """The host key is unknown and was not accepted, or it changed (exit 2)."""


@dataclass(frozen=True)
class Target:
    """Who and where: ``user@host:port``."""

    user: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.user}@{self.host}" + ("" if self.port == 22 else f":{self.port}")

    @property
    def known_hosts_name(self) -> str:
        """How known_hosts names this host."""
        return self.host if self.port == 22 else f"[{self.host}]:{self.port}"


def parse_target(host: str, port: int, option: str = "--host") -> Target:
    """``[USER@]HOST`` and a port as a :class:`Target` (user ``robot`` by default)."""
    user, at, name = host.rpartition("@")
    if not at:
        user = "robot"
    if not name or not re.fullmatch(r"[A-Za-z0-9._:\[\]-]+", name) or (at and not user):
        raise ParameterError(option, host, "must be [USER@]HOST, e.g. robot@ev3dev.local")
    if not 0 < port < 65536:
        raise ParameterError("--port", port, "must be a TCP port, 1 to 65535")
    return Target(user, name, port)


@dataclass(frozen=True)
class HostKeyPolicy:
    """How an unknown host key is treated.

    Attributes
    ----------
    known_hosts : Path
        The file the keys are checked against and an accepted key is written to.
    accept : str or None
        A fingerprint (``SHA256:...``) the user accepts beforehand.
    ask : callable or None
        ``ask(question) -> bool`` on a terminal; None: not interactive, never asked.
    """

    known_hosts: Path
    accept: str | None = None
    ask: Callable[[str], bool] | None = None


@dataclass(frozen=True)
class Credentials:
    """Where the log-in comes from.

    Attributes
    ----------
    identities : tuple of Path
        Private keys (empty: the SSH configuration's and the agent's).
    password : callable or None
        Returns the password when the brick asks for one (a prompt, or standard input read
        once); None: no password.
    """

    identities: tuple[Path, ...] = ()
    password: Callable[[], str | None] | None = None


@dataclass(frozen=True)
class LinkOptions:
    """Everything a connection needs."""

    target: Target
    hosts: HostKeyPolicy
    credentials: Credentials = Credentials()
    ssh_config: tuple[Path, ...] | None = None  # None: the user's ~/.ssh/config
    timeout_s: float = _TIMEOUT_S


# --- host keys -------------------------------------------------------------------------------


async def host_key(target: Target, timeout_s: float = _TIMEOUT_S) -> Any:
    """The server's host key (no log-in), or :class:`BrickLinkError`."""
    ssh: Any = need_asyncssh()
    try:
        key = await asyncio.wait_for(ssh.get_server_host_key(target.host, target.port),
                                     timeout_s)
    except (TimeoutError, OSError, ssh.Error) as exc:
        raise BrickLinkError(f"{target}: not reachable ({_why(exc)})") from None
    if key is None:
        raise BrickLinkError(f"{target}: the server showed no host key")
    return key


def known_host_status(known_hosts: Path, target: Target, key: Any) -> str:
    """``trusted``, ``changed`` (known with another key, or revoked) or ``unknown``."""
    ssh: Any = need_asyncssh()
    if not known_hosts.is_file():
        return "unknown"
    try:
        trusted, _ca, revoked, *_ = ssh.read_known_hosts(str(known_hosts)).match(
            target.host, target.host, target.port)
    except (ValueError, ssh.KeyImportError) as exc:
        raise ParameterError("--known-hosts", str(known_hosts), f"cannot be read: {exc}") \
            from None
    data = key.public_data
    if any(k.public_data == data for k in revoked):
        return "changed"
    if any(k.public_data == data for k in trusted):
        return "trusted"
    return "changed" if trusted else "unknown"


def _checked_host(opts: LinkOptions, key: Any) -> None:
    """Refuse a changed key; accept an unknown one only as the policy says (written down)."""
    t, pol = opts.target, opts.hosts
    fp = key.get_fingerprint("sha256")
    status = known_host_status(pol.known_hosts, t, key)
    if status == "trusted":
        return
    if status == "changed":
        raise HostKeyRefused(f"{t}: the host key is not the one {pol.known_hosts} holds for "
                             f"{t.known_hosts_name} (now {fp}): a reinstalled brick, or "
                             "someone in between; remove the old line only if you know why")
    if pol.accept is not None:
        if pol.accept != fp:
            raise HostKeyRefused(f"{t}: --accept-host-key {pol.accept} is not the host key "
                                 f"shown ({key.get_algorithm()} {fp})")
    elif pol.ask is None or not pol.ask(f"{t}: unknown host key {key.get_algorithm()} {fp}. "
                                        f"Trust it and add it to {pol.known_hosts}?"):
        raise HostKeyRefused(f"{t}: unknown host key {key.get_algorithm()} {fp}; check it on "
                             "the brick (ssh-keygen -lf /etc/ssh/ssh_host_ed25519_key.pub) and "
                             f"give --accept-host-key {fp}")
    pol.known_hosts.parent.mkdir(parents=True, exist_ok=True)
    with open(pol.known_hosts, "a") as fh:
        fh.write(f"{t.known_hosts_name} {key.export_public_key().decode().strip()}\n")


# --- the connection --------------------------------------------------------------------------


def _why(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, OSError | asyncio.TimeoutError) else \
        f"{type(exc).__name__}: {text}"


@contextlib.asynccontextmanager
async def connect(opts: LinkOptions, *, check_host: bool = True) -> Any:
    """Log in to the brick (after the host key check); yields the asyncssh connection."""
    ssh: Any = need_asyncssh()
    if check_host:
        _checked_host(opts, await host_key(opts.target, opts.timeout_s))
    pw = opts.credentials.password
    asked: list[bool] = []

    class Client(ssh.SSHClient):  # type: ignore[misc, name-defined]
        def password_auth_requested(self) -> str | None:
            if pw is None or asked:
                return None  # one try: a wrong password is not asked again and again
            asked.append(True)
            return pw()

    kw: dict[str, Any] = {"known_hosts": str(opts.hosts.known_hosts),
                          "username": opts.target.user, "client_factory": Client,
                          "connect_timeout": opts.timeout_s, "login_timeout": opts.timeout_s,
                          "keepalive_interval": 2.0, "keepalive_count_max": 3}
    if opts.credentials.identities:
        kw["client_keys"] = [str(p) for p in opts.credentials.identities]
    if opts.ssh_config is not None:
        kw["config"] = [str(p) for p in opts.ssh_config]
    try:
        conn = await ssh.connect(opts.target.host, opts.target.port, **kw)
    except ssh.PermissionDenied:
        raise BrickAuthError(f"{opts.target}: permission denied: the password was wrong or no "
                             "key was accepted (give --identity KEY, or --password-stdin)") \
            from None
    except ssh.HostKeyNotVerifiable as exc:
        raise HostKeyRefused(f"{opts.target}: host key not verifiable ({exc})") from None
    except (TimeoutError, OSError, ssh.Error) as exc:
        raise BrickLinkError(f"{opts.target}: not reachable ({_why(exc)})") from None
    try:
        yield conn
    finally:
        conn.close()
        with contextlib.suppress(Exception):
            await conn.wait_closed()


async def _cat(conn: Any, *paths: str) -> list[str]:
    """The lines of ``cat PATHS`` (an empty list when one of them is missing)."""
    res = await conn.run("cat " + " ".join(shlex.quote(p) for p in paths), check=False)
    if res.exit_status != 0:
        return []
    out = res.stdout
    return (out.decode() if isinstance(out, bytes) else out).splitlines()


# --- what the brick is -----------------------------------------------------------------------


@dataclass(frozen=True)
class BrickInfo:
    """What ``brick check`` finds.

    Attributes
    ----------
    target : str
    host_key : str
        The host key's algorithm and SHA256 fingerprint.
    kernel : str
        The kernel release (``4.14.117-ev3dev-2.3.5-ev3``): ev3dev's version.
    ev3dev : bool
        Whether it is an ev3dev kernel.
    python3 : bool
        Whether ``/usr/bin/python3`` is there.
    motors : dict of str to str
        Port letter -> driver name of each tacho motor.
    battery_v : float or None
        The battery voltage (None: no power_supply reading).
    boot_id : str
    """

    target: str
    host_key: str
    kernel: str
    ev3dev: bool
    python3: bool
    motors: dict[str, str]
    battery_v: float | None
    boot_id: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"target": self.target, "host_key": self.host_key, "kernel": self.kernel,
                "ev3dev": self.ev3dev, "python3": self.python3, "motors": dict(self.motors),
                "battery_v": self.battery_v, "boot_id": self.boot_id}


async def _info(conn: Any, opts: LinkOptions) -> BrickInfo:
    key = conn.get_server_host_key()
    version = await _cat(conn, "/proc/version")
    m = re.search(r"Linux version (\S+)", version[0] if version else "")
    kernel = m.group(1) if m else "unknown"
    boot = await _cat(conn, "/proc/sys/kernel/random/boot_id")
    motors: dict[str, str] = {}
    battery: float | None = None
    async with conn.start_sftp_client() as sftp:
        python3 = await sftp.exists("/usr/bin/python3")
        tacho = "/sys/class/tacho-motor"
        names = sorted(await sftp.listdir(tacho)) if await sftp.isdir(tacho) else []
        supplies = ("/sys/class/power_supply"
                    if await sftp.isdir("/sys/class/power_supply") else None)
        supply_names = sorted(await sftp.listdir(supplies)) if supplies else []
    for name in names:
        if name.startswith("."):
            continue
        lines = await _cat(conn, f"{tacho}/{name}/address", f"{tacho}/{name}/driver_name")
        if len(lines) == 2:
            port = lines[0].strip().rpartition("out")[2] or lines[0].strip()
            motors[port] = lines[1].strip()
    for name in supply_names:
        if "ev3" in name and "battery" in name:
            v = await _cat(conn, f"/sys/class/power_supply/{name}/voltage_now")
            with contextlib.suppress(ValueError, IndexError):
                battery = float(v[0]) / 1e6
    return BrickInfo(str(opts.target), f"{key.get_algorithm()} {key.get_fingerprint('sha256')}",
                     kernel, "ev3dev" in kernel, bool(python3), motors, battery,
                     boot[0].strip() if boot else "")


def brick_info(opts: LinkOptions) -> BrickInfo:
    """Connect and report what the brick is (``brick check``)."""
    async def go() -> BrickInfo:
        async with connect(opts) as conn:
            return await _info(conn, opts)

    return asyncio.run(go())


# --- running a program -----------------------------------------------------------------------


@dataclass(frozen=True)
class ProgramRun:
    """A program's run on the brick.

    Attributes
    ----------
    exit_status : int
        The program's exit status.
    log : Path
        Its log, as it streamed back.
    rows : int
        Data rows in the log.
    said : tuple of str
        What it printed (battery, countdown, how it ended).
    stderr : Path or None
        Lines of its standard error that are not the log (a traceback), if any.
    remote_dir : str
        Where its files are on the brick.
    boot_id : str
        The brick's boot when it ran.
    """

    exit_status: int
    log: Path
    rows: int
    said: tuple[str, ...]
    stderr: Path | None
    remote_dir: str
    boot_id: str


def _is_log_line(line: str, header_seen: bool) -> bool:
    s = line.strip()
    if not header_seen:
        return "," in s and not s.startswith(("Traceback", "File "))
    return bool(s) and (s[0].isdigit() or s[0] in "-#.")


async def _upload(conn: Any, files: list[Path], remote_dir: str) -> None:
    async with conn.start_sftp_client() as sftp:
        await sftp.makedirs(remote_dir, exist_ok=True)
        for f in files:
            await sftp.put(str(f), posixpath.join(remote_dir, f.name))


async def _answers_again(opts: LinkOptions, boot_id: str) -> bool | None:
    """After a lost link: None if the brick does not answer, else whether it rebooted."""
    try:
        async with connect(opts, check_host=False) as conn:
            now = await _cat(conn, "/proc/sys/kernel/random/boot_id")
    except (BrickLinkError, Ev3DriveError):
        return None
    return bool(now) and now[0].strip() != boot_id


def run_program(opts: LinkOptions, files: list[Path], program: str, log: Path, *,
                remote_dir: str, say: Callable[[str], None] = lambda s: None) -> ProgramRun:
    """Upload ``files`` to ``remote_dir``, run ``program`` (one of them) with its log on the
    session's standard error, and stream the log into ``log``.

    Raises
    ------
    BrickLinkLost
        The link went mid-run; the rows that came are in ``log`` renamed ``*.partial.csv``.
    BrickLinkError, BrickAuthError, HostKeyRefused
        Before the run: not reachable, refused, an unknown host key.
    """
    ssh: Any = need_asyncssh()
    log.parent.mkdir(parents=True, exist_ok=True)
    extra = log.with_name(log.stem + ".stderr.txt")

    async def go() -> ProgramRun:
        async with connect(opts) as conn:
            boot = await _cat(conn, "/proc/sys/kernel/random/boot_id")
            boot_id = boot[0].strip() if boot else ""
            await _upload(conn, files, remote_dir)
            said: list[str] = []
            rows = 0
            lost: BaseException | None = None
            header = False
            # -u: the program's words (battery, countdown) come as it says them, not at exit
            cmd = f"python3 -u {shlex.quote(posixpath.join(remote_dir, program))} /dev/stderr"
            with open(log, "w") as fh, open(extra, "w") as fx:
                try:
                    proc = await conn.create_process(cmd, encoding="utf-8", errors="replace")

                    async def words() -> None:
                        async for line in proc.stdout:
                            said.append(line.rstrip("\n"))
                            say(line.rstrip("\n"))

                    async def rows_in() -> None:
                        nonlocal rows, header
                        async for line in proc.stderr:
                            if _is_log_line(line, header):
                                fh.write(line)
                                fh.flush()
                                rows += header and not line.lstrip().startswith("#")
                                header = True
                            else:
                                fx.write(line)
                                fx.flush()

                    await asyncio.gather(words(), rows_in())
                    await proc.wait_closed()
                    status = proc.exit_status
                    if status is None or proc.exit_signal is not None:
                        lost = ConnectionError("the session closed without an exit status")
                except (ssh.Error, OSError, ConnectionError) as exc:
                    lost = exc
                    status = None
            if lost is None:
                kept = extra.stat().st_size > 0
                if not kept:
                    extra.unlink()
                return ProgramRun(int(status), log, rows, tuple(said), extra if kept else None,
                                  remote_dir, boot_id)
        # the connection is gone: keep what came under its own name, then ask the brick
        partial = log.with_name(log.stem + ".partial" + log.suffix)
        log.replace(partial)
        rebooted = await _answers_again(opts, boot_id)
        state = ("it answered again with a new boot id: it rebooted (power, or a crash) "
                 "during the run" if rebooted else
                 "it answered again, same boot: the link dropped, and the program got SIGHUP"
                 if rebooted is False else "it does not answer again")
        raise BrickLinkLost(f"{opts.target}: the link was lost during the run ({_why(lost)}); "
                            f"{state}; the {rows} rows that arrived are in {partial}",
                            partial, rows, rebooted)

    return asyncio.run(go())
