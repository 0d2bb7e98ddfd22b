"""The store's locks: the run's lock (``STORE.lock``: one run at a time, its token fences every
write) and the lock that serialises a store's data writes (``STORE.write-lock``).

Both are exclusive ``flock`` locks, taken, waited for and released by :mod:`filelock` (3.30 or
later: it opens an existing lock file without truncating it, never writes to it, and runs a
check on the locked descriptor before the acquire returns). What is railsweep's own: the
holder record and fencing token kept in STORE.lock (written here, through a descriptor of the
locked file), the refusal of links and of files not ours, the take-over of a stale lock and
the naming of a lock's holders.

Part of :mod:`railsweep.pipeline.store` (its docstring describes the store as a whole)."""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import socket
import stat
import uuid
from pathlib import Path

from ..errors import StoreError
from .layout import describe_error

WRITE_DRAIN_S = 30.0   # bound on waiting for a run's in-flight batch writes to finish
RUN_LOCK_WAIT_S = 0.5  # bound on waiting for STORE.lock: a run ending just then removes the
                       # file it holds, and filelock tries again on the file at the path now


def write_lock_path(path) -> Path:
    """The file whose flock serialises a store's data writes: ``STORE.write-lock`` next to it
    (made by :class:`StoreLock` when a run takes the store, removed when it ends)."""
    path = Path(path)
    return path.with_name(path.name + ".write-lock")


def check_own_file(fd: int, path, what: str) -> None:
    """Refuse one of railsweep's own files next to a store (the lock file, the write-lock
    file), open at ``fd``, that could make a write land elsewhere: a file that is not a
    regular file, or one with other hard links. StoreError (one line). A symbolic link is
    refused when it is opened (:func:`take_lock`)."""
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        kind = "not a regular file" if not stat.S_ISREG(info.st_mode) else (
            f"a file with {info.st_nlink} hard links")
        raise StoreError(f"{path}: the {what} is {kind}; railsweep writes only a regular file "
                         f"of its own there (remove it)")


def take_lock(path, what: str, timeout: float, on_locked=None):
    """Hold the exclusive flock of ``path`` (filelock; the file is made if missing, mode
    0644), waiting at most ``timeout`` s (-1: as long as it takes). Returns the held
    ``filelock.FileLock`` (``release()`` it), or None when another process still holds the
    lock after ``timeout``. The locked file is checked (:func:`check_own_file`), then
    ``on_locked(fd)`` runs on its descriptor (filelock's, borrowed); an error of either undoes
    the lock and is raised. StoreError (one line) when ``path`` is a symbolic link (filelock
    opens it with O_NOFOLLOW); OSError for what the file system refuses. No soft-lock
    fallback on a file system without flock: a soft lock would outlive a killed run."""
    import filelock

    def checked(fd: int) -> None:
        check_own_file(fd, path, what)
        if on_locked is not None:
            on_locked(fd)

    lock = filelock.FileLock(path, timeout=timeout, mode=0o644, thread_local=False,
                             fallback_to_soft=False, on_acquired=checked)
    try:
        lock.acquire()
    except filelock.Timeout:
        return None
    except OSError as error:
        if error.errno == errno.ELOOP:
            raise StoreError(f"{path}: the {what} is a symbolic link; railsweep writes only a "
                             f"regular file of its own there (remove the link)") from None
        raise
    return lock


def _flock_holders(path) -> str:
    """" (pid N)" naming the processes of this host holding a flock on the file at ``path``
    (Linux /proc/locks), or ""."""
    try:
        info = os.stat(path)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return ""
    wanted = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
    pids = sorted({line.split()[4] for line in lines
                   if "FLOCK" in line and len(line.split()) > 5 and line.split()[5] == wanted})
    return f" (pid {', '.join(pids)})" if pids else ""


@contextlib.contextmanager
def write_lock(path):
    """Exclusive lock of a store's data writes (the flock of :func:`write_lock_path`, across
    the processes of one host and, like STORE.lock, on file systems that share flock). A shard
    holds the chunks of several batches, and writing one chunk rewrites its shard (read,
    modify, write: Zarr's chunk-aligned writes need no synchronisation, writes into a shared
    shard do), so batch writes, resets and done flags take turns; each is milliseconds. Zarr
    replaces a shard file by renaming a complete new one, so a killed writer leaves the old
    shard whole. It is also the fence of the store's owner (:class:`StoreLock`): a batch checks
    that its run still owns the store while it holds this lock, right before it writes."""
    lock = take_lock(write_lock_path(path), "write-lock file", -1)
    try:
        yield
    finally:
        lock.release()


def lock_path(path) -> Path:
    """The lock file of a store: ``STORE.lock`` next to it."""
    path = Path(path)
    return path.with_name(path.name + ".lock")
def _process_start(pid: int) -> str | None:
    """Start time of a process in clock ticks since boot (Linux /proc), to tell a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rpartition(")")[2].split()[19]


def _pid_alive(pid) -> bool:
    if isinstance(pid, bool) or not isinstance(pid, int) or not 0 < pid < 2**31:
        return False   # not a pid this kernel can have (a damaged or forged lock file)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def read_lock_info(path: Path) -> dict:
    try:
        info = json.loads(path.read_text())
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


def _holder(info: dict) -> str:
    if not info:
        return "an unknown process"
    return (f"pid {info.get('pid', '?')} on host {info.get('host', '?')} since "
            f"{info.get('since', '?')}")


def lock_holder(path) -> dict | None:
    """The lock file's content if a live process on this host (or any process on another host)
    names itself in it, else None."""
    info = read_lock_info(lock_path(path))
    if not info:
        return None
    if info.get("host") != socket.gethostname():
        return info
    pid = info.get("pid")
    if _pid_alive(pid) and _process_start(pid) == info.get("start"):
        return info
    return None

LOCK_KEYS = ("pid", "host", "start", "since", "token")


def _lock_content(fd: int) -> dict | None:
    """The lock file's content read through its open fd: {} when empty, the dict when it is a
    railsweep lock (a JSON object of LOCK_KEYS), None when it is something else."""
    data = os.pread(fd, 1 << 16, 0)
    if not data.strip():
        return {}
    try:
        info = json.loads(data)
    except ValueError:
        return None
    return info if isinstance(info, dict) and set(info) <= set(LOCK_KEYS) and "pid" in info \
        else None


class StoreLock:
    """The exclusive writer lock of a store (see the module docstring). ``acquire`` creates the
    store's parent directories if needed; ``release`` removes the lock file and any of those
    directories left empty when no store was made. The lock and write-lock files are opened
    without following a symbolic link and must be regular files of railsweep's own
    (:func:`check_own_file`); a lock file holding anything but a railsweep lock is not
    overwritten."""

    def __init__(self, path):
        self.store = Path(path)
        self.path = lock_path(path)
        self.note = ""       # set when a stale lock was taken over
        self.token = uuid.uuid4().hex   # this invocation's token: its batches carry it
        self.drain_note = ""  # set when a batch write was still going on after WRITE_DRAIN_S
        self._lock = None    # filelock's hold of self.path
        self._fd = None      # this lock's descriptor of the locked file (its record's writes)
        self._info = {}
        self._made_dirs = []

    def acquire(self) -> "StoreLock":
        parent = self.path.parent
        missing = []
        probe = parent
        while not probe.exists() and probe != probe.parent:
            missing.append(probe)
            probe = probe.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise StoreError(f"{self.store}: cannot create the store's directory {parent} "
                             f"({describe_error(error)})") from None
        self._made_dirs = missing
        try:
            # the descriptor is duplicated while the file is locked: the same open file, so
            # the record written through it is the locked file's
            self._lock = take_lock(self.path, "lock file", RUN_LOCK_WAIT_S,
                                   on_locked=self._keep_descriptor)
        except StoreError:
            self._remove_made_dirs()
            raise
        except OSError as error:
            self._remove_made_dirs()
            raise StoreError(f"{self.store}: cannot create the lock file {self.path} "
                             f"({describe_error(error)}); is the directory writable?") from None
        if self._lock is None:
            info = read_lock_info(self.path)
            raise StoreError(f"{self.store}: another `railsweep run` is writing this store "
                             f"({_holder(info)}); wait for it to end or stop it")
        previous = _lock_content(self._fd)
        if previous is None:
            self._drop(remove=False)
            raise StoreError(f"{self.store}: {self.path} holds something other than a "
                             f"railsweep lock; not overwriting it (move it away if it is "
                             f"not needed)")
        host = socket.gethostname()
        if previous and previous.get("host") != host:
            self._drop(remove=False)
            raise StoreError(f"{self.store}: locked by a `railsweep run` on another host "
                             f"({_holder(previous)}); if no run is going on there, delete "
                             f"{self.path}")
        if previous:
            pid = previous.get("pid")
            alive = _pid_alive(pid) and _process_start(pid) == previous.get("start")
            gone = "no longer holds it" if alive else "is gone"
            self.note = (f"note: taking over the stale lock {self.path} of pid {pid} "
                         f"(since {previous.get('since', '?')}); that process {gone}")
        info = {"pid": os.getpid(), "host": host, "start": _process_start(os.getpid()),
                "since": datetime.datetime.now().isoformat(timespec="seconds"),
                "token": self.token}
        try:
            self._write_info(self._fd, info)
        except OSError as error:
            self._drop(remove=True)
            raise StoreError(f"{self.store}: cannot write the lock file {self.path} "
                             f"({describe_error(error)})") from None
        self._info = info
        try:
            self._fence()
        except BaseException:
            self._drop(remove=True)   # the token is gone with the file
            raise
        return self

    def _keep_descriptor(self, fd: int) -> None:
        self._fd = os.dup(fd)

    def _drop(self, remove: bool) -> None:
        """Undo an acquire: remove the lock file first when ``remove`` (while it is locked),
        release the lock and remove the directories the acquire made, if empty."""
        if remove:
            with contextlib.suppress(OSError):
                self.path.unlink()
        try:
            self._lock.release()
        finally:
            os.close(self._fd)
            self._lock = self._fd = None
        self._remove_made_dirs()

    def _fence(self) -> None:
        """With this run's token in the lock file, take the write lock once (waiting at most
        WRITE_DRAIN_S): a batch write of an earlier run still going on ends first, and every
        later one sees the token is not its own (:func:`_check_owner`). StoreError when a
        write of an earlier run holds the write lock longer (a stopped or stalled process)."""
        write_path = write_lock_path(self.store)
        try:
            writes = take_lock(write_path, "write-lock file", WRITE_DRAIN_S)
        except OSError as error:
            raise StoreError(f"{self.store}: cannot create the write-lock file {write_path} "
                             f"({describe_error(error)})") from None
        if writes is None:
            raise StoreError(
                f"{self.store}: a batch write of an earlier run still holds "
                f"{write_path}{_flock_holders(write_path)} after {WRITE_DRAIN_S:g} s (a "
                f"stopped or stalled worker); end that process, or wait for it, then run again")
        writes.release()

    @staticmethod
    def _write_info(fd: int, info: dict) -> None:
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        os.fsync(fd)

    def revoke(self) -> None:
        """Withdraw this run's token: from now on no batch of it writes
        (:func:`_check_owner`)."""
        if self._fd is None or self._info.get("token") is None:
            return
        self._info = {**self._info, "token": None}
        with contextlib.suppress(OSError):
            self._write_info(self._fd, self._info)

    def release(self) -> None:
        """Revoke the token, wait (at most WRITE_DRAIN_S) for a batch write of this run in
        flight (it holds the write lock), then remove the write-lock file (while holding it)
        and the lock file. A write still going on after the bound is named in ``drain_note``
        and keeps its write-lock file: the next run waits for it (:meth:`_fence`)."""
        if self._lock is None:
            return
        try:
            self.revoke()
            write_path = write_lock_path(self.store)
            try:
                writes = take_lock(write_path, "write-lock file", WRITE_DRAIN_S)
            except (OSError, StoreError):   # not a write-lock file of ours: none to wait for
                writes = False
            if writes is None:
                self.drain_note = (f"warning: a batch write of this run still holds "
                                   f"{write_path}{_flock_holders(write_path)} after "
                                   f"{WRITE_DRAIN_S:g} s; the next run waits for it")
            elif writes is not False:
                try:
                    write_path.unlink(missing_ok=True)   # no write is left
                finally:
                    writes.release()
            self.path.unlink(missing_ok=True)
        finally:
            try:
                self._lock.release()
            finally:
                os.close(self._fd)
                self._lock = self._fd = None
        if not self.store.exists():
            self._remove_made_dirs()

    def _remove_made_dirs(self) -> None:
        for directory in self._made_dirs:
            try:
                directory.rmdir()
            except OSError:
                break

    def __enter__(self) -> "StoreLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
