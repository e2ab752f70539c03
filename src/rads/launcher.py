"""Start the stack's nodes as separate processes, stream their logs, supervise, shut down cleanly.

Each node runs as ``python -m MODULE --ros-args --params-file FILE`` with the
launcher's own interpreter and environment (the ROS wheels need both).  Logs
are streamed line by line with a ``[node]`` prefix.  A node that exits on its
own is reported, and restarted when the scene's ``launch.restart_on_crash``
asks (at most ``max_restarts`` times).  Shutdown is ordered: SIGINT to the
nodes that publish, then to the recorder once they are gone (so it keeps their
last messages), SIGKILL for any node that does not exit in time, and finally
the Fast DDS shared-memory files no live process uses are removed.  Children get
SIGTERM if the launcher itself dies (PR_SET_PDEATHSIG).

The launch-script API (``examples/standing_wave.py``): a ``NodeSpec`` is one node process (its
node name, the module run with ``python -m``, its ROS parameters, and whether it stops after the
others as a recorder must); ``rads.stack.plan_stack(scene, StackOptions(...))`` gives the specs of
the stack that ``rads launch`` would start, to edit or extend; ``run_launch(specs, duration_s, env)``
starts, supervises and stops them and returns the exit status, and ``Launcher`` offers the same
steps one by one (``start``, ``supervise``, ``shutdown``) for a script that acts in between.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import yaml

from .shm import remove_stale_fast_dds_files

PR_SET_PDEATHSIG = 1


@dataclass
class NodeSpec:
    """One node process: ``python -m MODULE --ros-args --params-file`` (PARAMETERS, for every node in it)."""

    name: str  # the node's name, also its log prefix
    module: str  # e.g. rads_model.node
    parameters: dict = field(default_factory=dict)  # ROS parameters: bool, int, float, str or lists of one
    stops_last: bool = False  # the recorder: stopped after the publishers
    ends_run: bool = False  # its exit with status 0 ends the run (a simulated plant that reached its duration)


@dataclass
class _Child:
    spec: NodeSpec
    process: subprocess.Popen
    reader: threading.Thread
    restarts: int = 0
    reported: bool = False


def _die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def describe_exit(code: int) -> str:
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exited with status {code}"


class Launcher:
    def __init__(self, specs: list[NodeSpec], env: dict[str, str] | None = None, restart_on_crash: bool = False,
                 max_restarts: int = 3, stream: TextIO = sys.stdout, stop_timeout_s: float = 8.0,
                 stop_on_exit: bool = False):
        self.specs = specs
        self.env = dict(os.environ if env is None else env)
        self.restart_on_crash, self.max_restarts = restart_on_crash, max_restarts
        self.stream = stream
        self.stop_timeout_s = stop_timeout_s
        self.stop_on_exit = stop_on_exit  # a node that exits ends the run (lockstep: the loop cannot go on)
        self.children: dict[str, _Child] = {}
        self.crashes: list[tuple[str, int]] = []
        self._stopping = False
        self._stop_event = threading.Event()
        self._print_lock = threading.Lock()
        self._params_dir = tempfile.TemporaryDirectory(prefix="rads_launch_")

    def say(self, line: str, prefix: str = "launch") -> None:
        with self._print_lock:
            try:
                print(f"[{prefix}] {line}", file=self.stream, flush=True)
            except (BrokenPipeError, ValueError, OSError):
                pass  # a closed output must never stop the supervision or the shutdown

    def _params_file(self, spec: NodeSpec) -> Path:
        path = Path(self._params_dir.name) / f"{spec.name}.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": spec.parameters}}))
        return path

    def _spawn(self, spec: NodeSpec, restarts: int = 0) -> _Child:
        command = [sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(self._params_file(spec))]
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   env=self.env, start_new_session=True, preexec_fn=_die_with_parent, text=True,
                                   bufsize=1)
        reader = threading.Thread(target=self._pump, args=(spec.name, process), daemon=True)
        reader.start()
        self.say(f"started {spec.name} (pid {process.pid})")
        return _Child(spec, process, reader, restarts)

    def _pump(self, name: str, process: subprocess.Popen) -> None:
        for line in process.stdout:
            self.say(line.rstrip("\n"), prefix=name)

    def start(self) -> None:
        for spec in self.specs:
            self.children[spec.name] = self._spawn(spec)

    def request_stop(self, *_args) -> None:
        self._stop_event.set()

    def supervise(self, duration_s: float | None = None) -> None:
        """Watch the children until ``duration_s`` elapsed or ``request_stop`` (e.g. from SIGINT)."""
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop_event.is_set():
            if end is not None and time.monotonic() >= end:
                break
            self._check_children()
            if self._stop_event.is_set():
                break
            if all(c.process.poll() is not None and c.reported for c in self.children.values()):
                self.say("every node has exited")
                break
            self._stop_event.wait(0.1)

    def _check_children(self) -> None:
        for name, child in list(self.children.items()):
            code = child.process.poll()
            if code is None or child.reported or self._stopping:
                continue
            child.reported = True
            child.reader.join(timeout=1.0)
            if code == 0 and child.spec.ends_run:
                self.say(f"{name} finished the run: stopping the other nodes")
                self._stop_event.set()
                continue
            self.crashes.append((name, code))
            self.say(f"node {name} {describe_exit(code)} unexpectedly")
            if self.stop_on_exit:
                self.say(f"the run cannot go on without {name}: stopping the other nodes")
                self._stop_event.set()
            elif self.restart_on_crash and child.restarts < self.max_restarts:
                self.say(f"restarting {name} ({child.restarts + 1}/{self.max_restarts})")
                self.children[name] = self._spawn(child.spec, child.restarts + 1)

    def shutdown(self) -> dict[str, int]:
        """Ordered stop of every child; returns their exit codes."""
        self._stopping = True
        codes = {}
        for last in (False, True):
            group = [c for c in self.children.values() if c.spec.stops_last == last]
            if last and group:
                time.sleep(0.3)  # let the recorder drain what the publishers sent last
            for child in group:
                if child.process.poll() is None:
                    self._signal(child, signal.SIGINT)
            for child in group:
                codes[child.spec.name] = self._wait(child)
        self._clean_shared_memory()
        self._params_dir.cleanup()
        return codes

    def _signal(self, child: _Child, signum: int) -> None:
        try:
            os.killpg(child.process.pid, signum)
        except ProcessLookupError:
            pass

    def _wait(self, child: _Child) -> int:
        try:
            code = child.process.wait(timeout=self.stop_timeout_s)
        except subprocess.TimeoutExpired:
            self.say(f"{child.spec.name} did not stop within {self.stop_timeout_s:g} s: SIGKILL")
            self._signal(child, signal.SIGKILL)
            code = child.process.wait()
        child.reader.join(timeout=2.0)
        self.say(f"{child.spec.name} {describe_exit(code)}")
        return code

    def _clean_shared_memory(self) -> None:
        tool = Path(sys.executable).parent / "fastdds"
        if tool.exists():
            subprocess.run([str(tool), "shm", "clean"], env=self.env, capture_output=True, timeout=30)
        removed = remove_stale_fast_dds_files()
        if removed:
            self.say(f"removed {removed} stale Fast DDS shared-memory files")


def run_launch(specs: list[NodeSpec], duration_s: float | None = None, env: dict[str, str] | None = None,
               restart_on_crash: bool = False, max_restarts: int = 3, stream: TextIO = sys.stdout,
               stop_on_exit: bool = False) -> int:
    """Start, supervise until Ctrl-C/SIGTERM/duration (or a node with ``ends_run`` finished, or with
    ``stop_on_exit`` any node exited), shut down; 0 if no node failed.

    ``env``: the nodes' environment (default: this process's; ``rads.stack.ros_environment`` gives
    the one ``rads launch`` uses: domain, discovery range, the stack's Fast DDS profile)."""
    launcher = Launcher(specs, env, restart_on_crash, max_restarts, stream, stop_on_exit=stop_on_exit)
    previous = {s: signal.signal(s, launcher.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        launcher.start()
        launcher.supervise(duration_s)
    finally:
        codes = launcher.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)} or dict(launcher.crashes)
    if failed:
        launcher.say("failed nodes: " + ", ".join(f"{n} ({describe_exit(c)})" for n, c in failed.items()))
        return 1
    launcher.say("all nodes stopped cleanly")
    return 0
