"""One PX4 SITL process with SIH (airframe 10040), started and stopped by this harness only.

Each run gets a fresh working directory (PX4 keeps its parameters there, ``parameters.bson``, and
writes its ULog under ``log/``).  Parameters read only at boot (IMU rate, logger profile) are set in a
first short boot of the same directory, saved, and PX4 restarts with them.  The pxh shell is reached
through the ``px4-<command>`` clients of the build.  PX4 is always stopped the same way: the
``shutdown`` command, then SIGTERM, then SIGKILL, of the one PID this object started (never by name).
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import signal
import subprocess
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: The niceness this process started with.
BASE_NICE = os.getpriority(os.PRIO_PROCESS, 0)
#: How much the harness raises its own priority and PX4's while a run flies (niceness below the
#: one it started with; allowed to root only): PX4 in lockstep slows down under load and its
#: figures stay the same, but its MAVLink threads and the harness's setpoint stream are not in
#: lockstep, and starved for 1 s of PX4 time they are a lost link to PX4.
PRIORITY_BOOST = 5
BOOT_DONE = "Startup script returned"
SIH_AIRFRAME = "10040"


class Px4Error(RuntimeError):
    """PX4 did not start, a pxh command failed, or the process died."""


def pxh_lines(text: str) -> list[str]:
    """pxh commands of a start-up file: '#' starts a comment, ';' separates commands, blanks skipped."""
    out: list[str] = []
    for line in text.splitlines():
        for part in line.split("#", 1)[0].split(";"):
            if part.strip():
                out.append(part.strip())
    return out


def raise_priority() -> int:
    """Raise this process's priority by PRIORITY_BOOST where allowed; its niceness now."""
    with contextlib.suppress(PermissionError, OSError):
        os.setpriority(os.PRIO_PROCESS, 0, BASE_NICE - PRIORITY_BOOST)
    return os.getpriority(os.PRIO_PROCESS, 0)


class Px4Process:
    """``bin/px4 -i N -d BUILD/etc -w WORKDIR`` with SIH; console captured in ``WORKDIR/<name>.log``."""

    def __init__(self, build_dir: Path, workdir: Path, instance: int = 0, speed: float = 1.0,
                 say: Callable[[str], None] = print) -> None:
        self.build = Path(build_dir)
        self.bin = self.build / "bin"
        self.work = Path(workdir)
        self.instance = instance
        self.say = say
        self.proc: subprocess.Popen | None = None
        self.log_path = self.work / "px4.log"
        self._logf = None
        self._text, self._off = "", 0
        self.env = {k: v for k, v in os.environ.items() if not k.startswith(("PX4_", "GZ_", "HEADLESS"))}
        self.env.update(PX4_SYS_AUTOSTART=SIH_AIRFRAME, PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="quadx",
                        PX4_SIM_SPEED_FACTOR=f"{speed:g}")

    # -- process ----------------------------------------------------------------------------------
    def start(self, log_name: str = "px4.log") -> None:
        self.log_path = self.work / log_name
        self._text, self._off = "", 0
        self._logf = open(self.log_path, "wb")  # noqa: SIM115 - PX4 writes to it until stop()
        cmd = [str(self.bin / "px4"), "-i", str(self.instance), "-d", str(self.build / "etc"), "-w", str(self.work)]
        self.proc = subprocess.Popen(cmd, cwd=self.work, env=self.env, stdin=subprocess.DEVNULL, stdout=self._logf,
                                     stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=raise_priority)
        self.say(f"started PX4 pid {self.proc.pid} ({log_name})")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_boot(self, timeout_s: float = 90.0) -> None:
        end = time.monotonic() + timeout_s
        while BOOT_DONE not in self.console():
            if not self.alive():
                tail = " | ".join(self.console().strip().splitlines()[-3:])
                raise Px4Error(f"PX4 exited during start-up (rc={self.proc.returncode}): {tail}")
            if time.monotonic() > end:
                raise Px4Error(f"PX4 start-up script did not finish within {timeout_s:.0f} s")
            time.sleep(0.1)

    def stop(self) -> str:
        """``shutdown``, then SIGTERM, then SIGKILL of our own PID; returns how it ended."""
        if self.proc is None:
            return "not started"
        how = "already exited"
        if self.proc.poll() is None:
            self.client(["shutdown"], timeout=10)
            how = "shutdown"
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                how = "SIGTERM"
                try:
                    os.kill(self.proc.pid, signal.SIGTERM)
                    self.proc.wait(timeout=10)
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    how = "SIGKILL"
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(self.proc.pid, signal.SIGKILL)
                    self.proc.wait(timeout=10)
        if self._logf is not None:
            self._logf.close()
            self._logf = None
        self.say(f"PX4 pid {self.proc.pid} stopped ({how}, rc={self.proc.returncode})")
        return f"{how}, rc={self.proc.returncode}"

    # -- console and pxh ----------------------------------------------------------------------------
    def console(self) -> str:
        """PX4's console output so far (whole lines, ANSI colours removed)."""
        try:
            with open(self.log_path, "rb") as f:
                f.seek(self._off)
                chunk = f.read()
        except OSError:
            return self._text
        nl = chunk.rfind(b"\n") + 1
        if nl:
            self._off += nl
            self._text += ANSI.sub("", chunk[:nl].decode("utf-8", "replace"))
        return self._text

    def client(self, argv: list[str], timeout: float = 30.0) -> tuple[int, str]:
        """Run one pxh command through its ``px4-<cmd>`` client; (return code, output)."""
        exe = self.bin / f"px4-{argv[0]}"
        if not exe.exists():
            return 127, f"no pxh command {argv[0]!r} in this build (module not built in?)"
        try:
            r = subprocess.run([str(exe), "--instance", str(self.instance), *argv[1:]], cwd=self.work, env=self.env,
                               stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return 124, f"timed out after {timeout:.0f} s"
        return r.returncode, ANSI.sub("", (r.stdout + r.stderr).decode("utf-8", "replace")).strip()

    def pxh(self, line: str, strict: bool = True) -> dict:
        """One pxh line.  A failed ``<module> stop`` counts as done when ``<module> status`` says "not
        running" (in lockstep SITL a stop often times out although the module is gone)."""
        argv = shlex.split(line)
        rc, out = self.client(argv)
        res = {"cmd": line, "rc": rc, "output": out[-1500:]}
        if rc != 0 and len(argv) == 2 and argv[1] == "stop":
            _, status = self.client([argv[0], "status"])
            if "not running" in status:
                res["ok_by_status"] = "not running"
                rc = 0
        self.say(f"pxh> {line}  (rc={rc})" + (f": {out.splitlines()[-1]}" if out else ""))
        if rc != 0 and strict:
            raise Px4Error(f"pxh command failed (rc={rc}): {line}: {out[-400:]}")
        res["ok"] = rc == 0
        return res

    def set_params(self, values: Mapping[str, str]) -> list[dict]:
        return [self.pxh(f"param set {name} {value}") for name, value in values.items()]


def boot_pass(px4: Px4Process, values: Mapping[str, str], extra: Iterable[str] = ()) -> list[dict]:
    """First boot of the working dir: set ``values``, save, shut down; the next boot starts with them."""
    px4.start("px4_boot.log")
    try:
        px4.wait_boot()
        res = px4.set_params(values)
        res += [px4.pxh(line) for line in extra]
        res.append(px4.pxh("param save"))
        return res
    finally:
        px4.stop()
