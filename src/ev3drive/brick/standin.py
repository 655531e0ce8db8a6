"""A stand-in EV3 for tests: an SSH server on loopback whose robot is the fake brick.

:class:`StandinBrick` serves SSH (asyncssh) on ``127.0.0.1`` at an ephemeral port with a host
key generated for it, one user (``robot``) who logs in with a key or a password, SFTP into a
folder laid out like an ev3dev root file system (``/sys/class/tacho-motor``,
``/sys/class/power_supply``, ``/proc/version``, ``/etc/os-release``, the boot id, the robot's
home), and an ``exec`` that understands two commands, ``cat FILE...`` and
``python3 PROGRAM [ARGS]``: the program runs under the real python-ev3dev2 against that sysfs
tree on a virtual clock (:func:`ev3drive.export.sil.fake_brick_command`: the program's sleeps
advance the clock, its reads of the time read it, nothing really sleeps). Its standard output
and error are the channel's, as sshd would pass them.

Faults for tests, all counted in what the program writes, never in wall-clock time:
``drop_after_lines`` (the link goes: the connection is cut after that many lines of the
program's standard error, and the program gets SIGHUP as from a closing sshd),
``reboot_after_lines`` (the brick loses power: the program is killed without a word, the
connection cut, and the brick comes back with a new boot id), and a slow link
(``chunk_bytes``: the program's output is sent in pieces that small, each a separate write and
a yield of the server's loop), and a link that goes silent (``silent_drop_after_lines``: a
Wi-Fi that vanishes: nothing passes either way from then on, the program gets no signal and
runs on; the connection is cut once the program has ended).

The session's standard input reaches the program's (live tuning reads it). With ``paced`` the
virtual clock is paced by the host: the program's every sleep takes one byte of a gate the
stand-in fills with one byte per row the host answers (its heartbeat ``h K``), written after
what the host sent, so the program sleeps into sample k + 1 only once the host has answered
row k, and a line the host sends after row k is in the program's input before sample k + 2
(a paced program has no countdown: its sleeps would wait for rows that do not come). A link
gone silent, or the host's end of input, opens the gate: the clock runs free. What the
program writes is also kept brick-side in its run's ``_stdout.txt`` and ``_stderr.txt``,
whatever became of the link.
"""

from __future__ import annotations

import asyncio
import os
import re
import shlex
import signal
import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.brick._ssh import need_asyncssh
from ev3drive.export.sil import fake_brick_command, fake_sysfs

__all__ = ["KERNEL_RELEASE", "Faults", "StandinBrick"]

#: The kernel release the stand-in reports (an ev3dev-stretch image's).
KERNEL_RELEASE = "4.14.117-ev3dev-2.3.5-ev3"
USER = "robot"
_ROW_ANSWER = re.compile(rb"h \d+")  # the host's heartbeat for a row: one sleep of the clock


@dataclass
class Faults:
    """What goes wrong on the stand-in (None / 0: nothing). Counted in lines of the program's
    standard error (its log, when the program writes it there)."""

    drop_after_lines: int | None = None
    reboot_after_lines: int | None = None
    silent_drop_after_lines: int | None = None
    chunk_bytes: int = 0
    refuse_exec: bool = False


@dataclass
class StandinBrick:
    """An SSH server on loopback that behaves like an ev3dev brick (see the module).

    Parameters
    ----------
    folder : path
        Where its file system and keys live (created).
    password : str
        The robot user's password.
    motors : dict
        Port letter -> fake-brick motor options (``driver``, ``km``, ``reversed``).
    battery_v : float
        The battery voltage its power_supply reports.
    km, tm_s : float
        The fake motors' gain (deg/s per %) and time constant (s).
    faults : Faults
    paced : bool
        Pace the virtual clock by the host's lines (see the module).
    events : list of dict
        The fake brick's events of every run (:func:`~ev3drive.export.sil.run_on_fake_brick`).

    Attributes
    ----------
    port : int
        The listening port (after :meth:`start`).
    client_key : Path
        A private key the robot user accepts (OpenSSH format, no passphrase).
    host_key : asyncssh.SSHKey
        The server's host key.
    boots : int
        How many times it has booted (a reboot fault adds one).
    runs : list of dict
        Each exec: the command, the exit status, the fake brick's record file.
    """

    folder: Path
    password: str = "maker"
    motors: dict[str, dict] = field(default_factory=lambda: {"B": {}, "C": {}})
    battery_v: float = 8.0
    km: float = 7.0
    tm_s: float = 0.1
    faults: Faults = field(default_factory=Faults)
    paced: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)
    port: int = 0
    boots: int = 0
    runs: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        ssh = need_asyncssh()
        self.folder = Path(self.folder).resolve()
        self.root = self.folder / "root"
        self.home = self.root / "home" / USER
        self.home.mkdir(parents=True, exist_ok=True)
        self.host_key = ssh.generate_private_key("ssh-ed25519")  # type: ignore[attr-defined]
        user_key = ssh.generate_private_key("ssh-ed25519")  # type: ignore[attr-defined]
        self.client_key = self.folder / "robot_key"
        user_key.write_private_key(str(self.client_key))
        os.chmod(self.client_key, 0o600)
        self._authorized = user_key.export_public_key().decode()
        fake_sysfs(self.root / "sys" / "class", {p: m.get("driver", "lego-ev3-l-motor")
                                                 for p, m in self.motors.items()},
                   battery_v=self.battery_v)
        (self.root / "etc").mkdir(exist_ok=True)
        (self.root / "etc" / "os-release").write_text(
            'PRETTY_NAME="ev3dev-stretch (stand-in)"\nNAME="ev3dev"\nID=ev3dev\n')
        (self.root / "proc").mkdir(exist_ok=True)
        (self.root / "proc" / "version").write_text(
            f"Linux version {KERNEL_RELEASE} (stand-in of ev3drive) #1 PREEMPT\n")
        (self.root / "usr" / "bin").mkdir(parents=True, exist_ok=True)
        (self.root / "usr" / "bin" / "python3").write_text("")
        self._boot()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._conns: set[Any] = set()
        self._ended: list[threading.Event] = []  # one per run: set when its program has ended

    def wait_for_run(self, index: int = -1, timeout_s: float = 600.0) -> dict[str, Any]:
        """Return the record of run ``index`` once its program has ended on the stand-in.

        A client sees a dropped link before the brick's side has reaped the program; a test
        that reads what the brick recorded waits for it here (``timeout_s`` only bounds a hang).

        Raises
        ------
        TimeoutError
            If the program has not ended within ``timeout_s``.
        """
        if not self._ended[index].wait(timeout_s):
            raise TimeoutError(f"stand-in run {index}: its program has not ended")
        return self.runs[index]

    # --- the brick's life ------------------------------------------------------------------

    def _boot(self) -> None:
        self.boots += 1
        d = self.root / "proc" / "sys" / "kernel" / "random"
        d.mkdir(parents=True, exist_ok=True)
        (d / "boot_id").write_text(f"{uuid.uuid4()}\n")

    @property
    def boot_id(self) -> str:
        """The current boot's id."""
        return (self.root / "proc" / "sys" / "kernel" / "random" / "boot_id").read_text().strip()

    def known_hosts_line(self) -> str:
        """The known_hosts line of this server (``[127.0.0.1]:PORT key``)."""
        return f"[127.0.0.1]:{self.port} {self.host_key.export_public_key().decode().strip()}\n"

    def fingerprint(self) -> str:
        """The host key's SHA256 fingerprint, as ssh prints it."""
        return self.host_key.get_fingerprint("sha256")

    # --- serving ---------------------------------------------------------------------------

    def start(self) -> StandinBrick:
        """Serve in a thread of its own (its own event loop); return self once listening."""
        ready = threading.Event()
        failed: list[BaseException] = []

        def serve() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._listen())
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                failed.append(exc)
                ready.set()
                return
            ready.set()
            loop.run_forever()
            loop.run_until_complete(self._close())
            loop.close()

        self._thread = threading.Thread(target=serve, name="standin-brick", daemon=True)
        self._thread.start()
        ready.wait()
        if failed:
            raise failed[0]
        return self

    def stop(self) -> None:
        """Stop serving and join the thread."""
        if self._loop is not None and self._thread is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join()
            self._thread = None

    def __enter__(self) -> StandinBrick:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    async def _listen(self) -> None:
        ssh: Any = need_asyncssh()
        brick = self

        class Server(ssh.SSHServer):  # type: ignore[misc, name-defined]
            def connection_made(self, conn: Any) -> None:
                self.conn = conn
                brick._conns.add(conn)

            def connection_lost(self, exc: Exception | None) -> None:
                brick._conns.discard(self.conn)

            def begin_auth(self, username: str) -> bool:
                if username == USER:
                    self.conn.set_authorized_keys(ssh.import_authorized_keys(brick._authorized))
                return True

            def password_auth_supported(self) -> bool:
                return True

            def validate_password(self, username: str, password: str) -> bool:
                return username == USER and password == brick.password

        def sftp_factory(chan: Any) -> Any:
            return ssh.SFTPServer(chan, chroot=str(brick.root).encode())

        self._server = await ssh.create_server(
            Server, "127.0.0.1", 0, server_host_keys=[self.host_key],
            process_factory=self._exec, sftp_factory=sftp_factory, allow_scp=False,
            encoding=None)
        self.port = self._server.sockets[0].getsockname()[1]

    async def _close(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    def _local(self, path: str) -> str:
        """A brick path as the stand-in's file (``/dev/...`` stays the process's own)."""
        if path.startswith("/dev/"):
            return path
        p = Path(path)
        return str(self.root / p.relative_to("/")) if p.is_absolute() else str(self.home / p)

    async def _exec(self, process: Any) -> None:
        words = shlex.split(process.command or "")
        if words[:1] == ["cat"] and len(words) > 1:
            code = 0
            for w in words[1:]:
                f = Path(self._local(w))
                if f.is_file():
                    process.stdout.write(f.read_bytes())
                else:
                    process.stderr.write(f"cat: {w}: No such file or directory\n".encode())
                    code = 1
            process.exit(code)
            return
        if words[:2] == ["python3", "-u"]:  # unbuffered output: the pipes below read as it comes
            del words[1]
        if self.faults.refuse_exec or len(words) < 2 or words[0] != "python3":
            process.stderr.write(f"stand-in: {process.command!r}: only `python3 PROGRAM` runs "
                                 "here\n".encode())
            process.exit(127)
            return
        n = len(self.runs)
        work = self.folder / "runs" / f"{n}"
        work.mkdir(parents=True, exist_ok=True)
        argv, env = fake_brick_command(self._local(words[1]), work, self.root / "sys" / "class",
                                       self.motors, args=tuple(self._local(w) for w in words[2:]),
                                       km=self.km, tm_s=self.tm_s, events=self.events)
        record: dict[str, Any] = {"command": process.command, "exit_status": None,
                                  "record": str(work / "_brick.json"), "fault": None,
                                  "work": str(work)}
        self.runs.append(record)
        ended = threading.Event()
        self._ended.append(ended)
        try:
            await self._run_child(process, argv, env, record)
        finally:
            ended.set()

    async def _run_child(self, process: Any, argv: list[str], env: dict[str, str],
                         record: dict[str, Any]) -> None:
        gate_r, gate_w = os.pipe() if self.paced else (-1, -1)
        if self.paced:
            env = {**env, "BRICK_GATE_FD": str(gate_r)}
        child = await asyncio.create_subprocess_exec(
            *argv, cwd=self.home, env=env, stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            pass_fds=(gate_r,) if self.paced else ())
        gate = [gate_w] if self.paced else []
        if self.paced:
            os.close(gate_r)

        def grant(n: int) -> None:
            if gate:
                try:
                    os.write(gate[0], b"g" * n)
                except OSError:  # the program has ended
                    free()

        def free() -> None:
            if gate:
                os.close(gate.pop())

        cut = asyncio.Event()  # the link is gone: nothing passes either way
        work = Path(record["work"])

        async def feed() -> None:
            part = b""
            while True:
                data = await process.stdin.read(4096)
                if not data:
                    break
                if cut.is_set():
                    continue
                try:
                    child.stdin.write(data)
                    await child.stdin.drain()
                except (BrokenPipeError, ConnectionResetError):
                    break
                *lines, part = (part + data).split(b"\n")
                # after the lines: they are there when it wakes
                grant(sum(1 for ln in lines if _ROW_ANSWER.fullmatch(ln)))
            free()
            if not cut.is_set() and child.stdin is not None:
                child.stdin.close()

        async def pump(stream: Any, out: Any, count: bool, kept: Path) -> None:
            lines = 0
            f = self.faults
            limit = next((v for v in (f.drop_after_lines, f.reboot_after_lines,
                                      f.silent_drop_after_lines) if v is not None), None)
            with open(kept, "wb") as fk:
                while True:
                    line = await stream.readline()
                    if not line:
                        return
                    fk.write(line)
                    fk.flush()
                    if cut.is_set():
                        continue  # the link is gone: the program's words go nowhere
                    if count and limit is not None and lines >= limit:
                        cut.set()
                        if f.silent_drop_after_lines is not None:
                            record["fault"] = "silent"
                            free()
                        else:
                            await self._fault(process, child, record)
                        continue
                    lines += count
                    step = f.chunk_bytes or len(line)
                    for i in range(0, len(line), step):
                        out.write(line[i:i + step])
                        await out.drain()
                        if f.chunk_bytes:
                            await asyncio.sleep(0)

        feeder = asyncio.ensure_future(feed())
        await asyncio.gather(pump(child.stdout, process.stdout, False, work / "_stdout.txt"),
                             pump(child.stderr, process.stderr, True, work / "_stderr.txt"))
        code = await child.wait()
        feeder.cancel()
        free()
        record["exit_status"] = code
        if record["fault"] == "silent":
            process.channel.get_connection().abort()  # what keepalives would find in the end
        elif not cut.is_set():
            process.exit(code if code >= 0 else 128 - code)

    async def _fault(self, process: Any, child: Any, record: dict[str, Any]) -> None:
        if self.faults.reboot_after_lines is not None:
            record["fault"] = "reboot"
            child.send_signal(signal.SIGKILL)  # the power goes: no end line, no stop
            process.channel.get_connection().abort()
            self._boot()
        else:
            record["fault"] = "drop"
            process.channel.get_connection().abort()
            child.send_signal(signal.SIGHUP)  # as sshd hangs up the session's processes
