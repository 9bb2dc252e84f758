"""Who local worker processes run as, and the folders they share with the platform.

A platform running as root never runs service code as root. Each service version's workers
get a uid of their own (allocated from a range and kept in Redis; no account is needed),
all in the group ``brass`` (created on demand); ``BRASS_WORKER_USER`` names one existing
account to use for every worker instead. Separate uids keep one service's workers out of
another's processes (``/proc/<pid>/environ``, memory) and files, where its Redis password
and its callers' data live.

What workers share with the platform, through the group: the dataset store and its cache
(group-writable folders with the set-group-id bit, so whatever either side creates there
stays shared; both sides create with umask 002), the payload folder (the group may create
files and open them by name, not list them), and the broker's unix socket. A worker is
handed these folders as open descriptors and reaches them as ``/proc/self/fd/N``: their
parents (a 0700 ``~/.brass``, ``/root``, pytest's 0700 temporary folder) stay closed to it.
The same goes for the Python installation when the worker's uid cannot reach it by name
(pyenv under ``/root``): the interpreter runs from its descriptor, with the platform's site
folders added (``interpreter``).
"""

from __future__ import annotations

import grp
import logging
import os
import pwd
import site
import stat
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from brass import _keys

log = logging.getLogger("brass.workers")
WORKER_GROUP = "brass"
UID_BASE = 2_000_000  # far above any distribution's own range
SHARED_UMASK = 0o002
_NEXT_UID = "__next__"


CLONE_NEWNET = 0x40000000


def leave_network() -> None:
    """Move this process into a network namespace of its own, with nothing in it but a
    loopback that is down: no TCP or UDP to anywhere, this host included. Unix sockets and
    files still work (the broker's and the gateway's sockets). Needs root."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        raise OSError(ctypes.get_errno(), "unshare(CLONE_NEWNET) failed")


@dataclass(frozen=True)
class WorkerAccount:
    uid: int
    gid: int
    network: bool = True         # False: the worker gets a network namespace of its own

    def become(self) -> None:
        """In a forked child before it runs the worker: leave the network unless allowed,
        drop every group but the worker group, then root; only then ask for SIGTERM when
        the platform dies (changing the uid clears that request)."""
        from .runtimes import die_with_parent

        if not self.network:
            leave_network()
        os.setgroups([])
        os.setgid(self.gid)
        os.setuid(self.uid)
        os.umask(SHARED_UMASK)
        die_with_parent()


def runs_as_root() -> bool:
    return os.geteuid() == 0


def worker_group() -> int:
    """The gid of the ``brass`` group, created (as a system group) if it is missing."""
    try:
        return grp.getgrnam(WORKER_GROUP).gr_gid
    except KeyError:
        made = subprocess.run(["groupadd", "--system", WORKER_GROUP], capture_output=True,
                              text=True)
        if made.returncode not in (0, 9):  # 9: another process created it meanwhile
            raise RuntimeError(f"cannot create the worker group {WORKER_GROUP!r}: "
                               f"{made.stderr.strip()}") from None
        return grp.getgrnam(WORKER_GROUP).gr_gid


class WorkerAccounts:
    """The account each service version's workers run as (``redis``: a sync client with
    full rights). ``configured``: an account name for all workers."""

    def __init__(self, redis: Any, configured: str | None = None) -> None:
        self.redis = redis
        self.configured = configured
        if configured:
            try:
                entry = pwd.getpwnam(configured)
            except KeyError:
                raise ValueError(f"BRASS_WORKER_USER={configured!r}: no such user") from None
            if entry.pw_uid == 0:
                raise ValueError(f"BRASS_WORKER_USER={configured!r} is root; name an "
                                 "unprivileged account")
            self.gid = entry.pw_gid
            self._fixed: WorkerAccount | None = WorkerAccount(entry.pw_uid, entry.pw_gid)
        else:
            self.gid = worker_group()
            self._fixed = None

    def for_service(self, service_version: str) -> WorkerAccount:
        if self._fixed is not None:
            return self._fixed
        uid = self.redis.hget(_keys.WORKER_UIDS, service_version)
        if uid is None:
            offered = UID_BASE + int(self.redis.hincrby(_keys.WORKER_UIDS, _NEXT_UID, 1))
            self.redis.hsetnx(_keys.WORKER_UIDS, service_version, offered)
            uid = self.redis.hget(_keys.WORKER_UIDS, service_version)
        return WorkerAccount(int(uid), self.gid)


def share_tree(root: Path, gid: int) -> None:
    """Give group ``gid`` read access to everything under ``root`` and write access to its
    folders (set-group-id, so new entries join the group)."""
    root.mkdir(parents=True, exist_ok=True)
    for folder, _, files in os.walk(root):
        _share(Path(folder), gid, stat.S_ISGID | stat.S_IRWXG)
        for name in files:
            _share(Path(folder) / name, gid, stat.S_IRGRP)


def share_drop_box(folder: Path, gid: int) -> None:
    """The payload folder: group members create and open files by name, never list them."""
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chown(folder, -1, gid)
    os.chmod(folder, stat.S_ISGID | stat.S_IRWXU | stat.S_IWGRP | stat.S_IXGRP)


def share_socket(socket_path: Path, gid: int) -> None:
    """The broker's socket, for the group; its folder only to search (never to list)."""
    folder = socket_path.parent
    os.chown(folder, -1, gid)
    os.chmod(folder, stat.S_IMODE(folder.stat().st_mode) | stat.S_IXGRP)
    os.chown(socket_path, -1, gid)
    os.chmod(socket_path, stat.S_IRWXU | stat.S_IRWXG)


def _share(path: Path, gid: int, bits: int) -> None:
    try:
        info = path.lstat()
        if stat.S_ISLNK(info.st_mode):
            return
        if info.st_gid != gid:
            os.chown(path, -1, gid)
        if stat.S_IMODE(info.st_mode) & bits != bits:
            os.chmod(path, stat.S_IMODE(info.st_mode) | bits)
    except FileNotFoundError:  # removed meanwhile (a temporary file)
        pass


class FolderHandles:
    """Open descriptors of folders a worker reaches as ``/proc/self/fd/N``."""

    def __init__(self) -> None:
        self.fds: list[int] = []

    def path(self, folder: Path) -> str:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        self.fds.append(fd)
        return f"/proc/self/fd/{fd}"

    def close(self) -> None:
        for fd in self.fds:
            os.close(fd)
        self.fds = []


# Run the worker module with the platform's site folders (and their .pth files: editable
# installs) when the interpreter is started from a descriptor, outside its virtualenv.
_BOOTSTRAP = ("import os, runpy, site\n"
              "for folder in os.environ.pop('BRASS_SITE_DIRS').split(os.pathsep):\n"
              "    site.addsitedir(folder)\n"
              "runpy.run_module('brass.worker', run_name='__main__', alter_sys=True)\n")


def reachable(path: Path, account: WorkerAccount) -> bool:
    """Whether ``account`` may search every folder from ``/`` down to ``path``."""
    resolved = Path(os.path.realpath(path))
    folders = [*reversed(resolved.parents), resolved] if resolved.is_dir() else \
        list(reversed(resolved.parents))
    for folder in folders:
        info = folder.stat()
        bit = (stat.S_IXUSR if info.st_uid == account.uid else
               stat.S_IXGRP if info.st_gid == account.gid else stat.S_IXOTH)
        if not info.st_mode & bit:
            return False
    return True


def reachable_path(path: str, account: WorkerAccount, handles: FolderHandles) -> str:
    """``path``, or the descriptor path of it if ``account`` could not reach it."""
    if not Path(path).is_dir() or reachable(Path(path), account):
        return path
    return handles.path(Path(path))


def interpreter(account: WorkerAccount, handles: FolderHandles) -> tuple[list[str],
                                                                         dict[str, str]]:
    """The command that starts ``python -m brass.worker`` as ``account``, and what it
    adds to the environment."""
    executable = Path(os.path.realpath(sys.executable))
    base = Path(os.path.realpath(sys.base_prefix))
    if reachable(executable, account) and reachable(base, account):
        return [sys.executable, "-m", "brass.worker"], {}
    if not executable.is_relative_to(base):
        raise RuntimeError(f"workers run as uid {account.uid} cannot reach the Python "
                           f"interpreter {executable}; install Python where they can")
    home = handles.path(base)
    sites = [reachable_path(p, account, handles) for p in site.getsitepackages()
             if Path(p).is_dir()]
    libraries = [f"{home}/lib", *filter(None, [os.environ.get("LD_LIBRARY_PATH")])]
    return [f"{home}/{executable.relative_to(base)}", "-c", _BOOTSTRAP], {
        "PYTHONHOME": home, "LD_LIBRARY_PATH": os.pathsep.join(libraries),
        "BRASS_SITE_DIRS": os.pathsep.join(sites)}
