"""Start ROS executables the way ``ros2 run`` does, inside a local-only DDS environment.

No ros2cli exists on PyPI, so tests, benchmarks, the replay tool and the demo resolve
``<package>/<executable>`` through the ament index exactly like ``ros2 run``: the executable is
``get_package_prefix(package)/lib/<package>/<executable>``.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import signal
import sys
import tempfile
from pathlib import Path

_REPO_CONFIG = Path(__file__).resolve().parents[1] / "config"
SHM_PROFILE_NAME = "fastdds_shm_only.xml"


def shm_profile_path() -> Path:
    """Path of the shared-memory-only Fast DDS profile (installed share/ or the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("maptr_ros")) / "config" / SHM_PROFILE_NAME
        if installed.is_file():
            return installed
    except Exception:
        pass
    path = _REPO_CONFIG / SHM_PROFILE_NAME
    if not path.is_file():
        raise FileNotFoundError(f"Fast DDS shared-memory profile not found: {path}")
    return path


def ament_prefix() -> str:
    """The ament prefix of this interpreter's environment (the venv when set up by setup.sh)."""
    return os.environ.get("AMENT_PREFIX_PATH") or sys.prefix


DOMAIN_RANGE = (10, 233)  # ROS_DOMAIN_IDs handed out here (Fast DDS's ports allow up to 232)
_DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "maptr_ros_domains"
_held: dict = {}  # domain id -> open lock file of the domains this process holds


def claim_domain() -> int:
    """A ROS_DOMAIN_ID in ``DOMAIN_RANGE`` no other process on this machine holds, held by this
    process until :func:`release_domain` or its end.

    Each domain has a lock file under the temporary directory (``maptr_ros_domains/<id>.lock``);
    holding the domain is holding an exclusive ``flock`` on it, so concurrent test runs, tools and
    benchmarks never share a domain, and a crashed process frees its domains. The least recently
    claimed free domain is taken (lock files are touched when claimed), so a domain just released
    is not reused while others are free.

    Raises:
        RuntimeError: every domain of the range is held.
    """
    _DOMAIN_LOCKS.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        _DOMAIN_LOCKS.chmod(0o1777)  # shared by every user of the machine

    def last_claimed(domain: int) -> float:
        try:
            return (_DOMAIN_LOCKS / f"{domain}.lock").stat().st_mtime
        except OSError:
            return 0.0

    candidates = [d for d in range(*DOMAIN_RANGE) if d not in _held]
    random.shuffle(candidates)  # ties (never claimed) in random order
    for domain in sorted(candidates, key=last_claimed):
        path = _DOMAIN_LOCKS / f"{domain}.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        os.utime(fd)
        _held[domain] = fd
        return domain
    raise RuntimeError(
        f"no free ROS domain in {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1] - 1} (locks in {_DOMAIN_LOCKS})"
    )


def release_domain(domain: int) -> None:
    """Give back a domain of :func:`claim_domain` (its processes should have ended)."""
    fd = _held.pop(int(domain), None)
    if fd is not None:
        os.close(fd)  # closing the file drops the lock


def local_dds_env(domain_id: int | None = None, base: dict | None = None) -> dict:
    """Environment for a ROS process that talks over shared memory only, on its own domain.

    Args:
        domain_id: ROS_DOMAIN_ID to use; when None, one of :func:`claim_domain` (held by this
            process until it ends or releases it).
        base: environment to start from (default: ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(shm_profile_path())
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else claim_domain())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", ament_prefix())
    env.pop("RMW_IMPLEMENTATION", None)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def resolve_executable(package: str, executable: str) -> Path:
    """``ros2 run`` resolution: ``<prefix of package>/lib/<package>/<executable>``.

    Raises:
        FileNotFoundError: the package is not in the ament index or has no such executable.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    os.environ.setdefault("AMENT_PREFIX_PATH", ament_prefix())  # the venv route sources nothing
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as exc:
        raise FileNotFoundError(
            f"package '{package}' is not in the ament index (AMENT_PREFIX_PATH="
            f"{os.environ.get('AMENT_PREFIX_PATH', '')}); run scripts/setup.sh"
        ) from exc
    path = Path(prefix) / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f"no executable '{executable}' in package '{package}' ({path})")
    return path


def ros2_run_argv(package: str, executable: str, *args: str) -> list[str]:
    """argv that runs ``ros2 run <package> <executable> <args...>`` (exec'd directly, no wrapper)."""
    return [str(resolve_executable(package, executable)), *args]


def start_logged(argv, env: dict | None, log_path, echo_command: bool = False, new_session: bool = False):
    """Start ``argv`` (a ``subprocess.Popen``) with stdout and stderr into the file ``log_path``.

    Args:
        env: its environment (None: this process's).
        echo_command: the log's first line is ``$ <argv>``.
        new_session: in a session of its own (signals to this process group do not reach it).
    """
    import subprocess

    with open(log_path, "w") as log:  # the child keeps its own descriptor of the file
        if echo_command:
            log.write("$ " + " ".join(map(str, argv)) + "\n")
            log.flush()
        return subprocess.Popen(
            argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=new_session
        )


def stop_process(proc, sig: int = signal.SIGINT, timeout_s: float = 10.0, term_timeout_s: float = 5.0) -> int:
    """Stop a started process: ``sig`` and ``timeout_s`` to exit, then SIGTERM (when ``sig`` was
    another) and ``term_timeout_s``, then SIGKILL. Returns its exit code (negative: the signal
    that ended it)."""
    import subprocess

    if proc.poll() is None:
        proc.send_signal(sig)
        steps = [timeout_s] + ([term_timeout_s] if sig != signal.SIGTERM else [])
        for i, wait_s in enumerate(steps):
            try:
                return proc.wait(wait_s)
            except subprocess.TimeoutExpired:
                if i + 1 < len(steps):
                    proc.terminate()
        proc.kill()
    return proc.wait()


def clean_stale_shm(timeout_s: float = 30.0) -> bool:
    """``fastdds shm clean``: remove the Fast DDS shared-memory segments and port locks that
    hard-killed processes left behind (segments of live processes are kept). True when it ran.

    Added by the bag-tools helper: the demo and the replay call it before they start DDS.
    """
    import shutil
    import subprocess

    exe = Path(sys.prefix) / "bin" / "fastdds"
    exe = str(exe) if exe.is_file() else shutil.which("fastdds")
    if not exe:
        return False
    try:
        done = subprocess.run(
            [exe, "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=timeout_s
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return done.returncode == 0
