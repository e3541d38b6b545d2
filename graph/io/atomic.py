"""Safe outputs: a guard run before any work, and atomic replacement of files and folders.

**The guard** (:func:`check_outputs`, rules in docs/cli-behaviour.md) refuses before anything is
computed an output that is (by symlink, ``..`` or hard link) an input or another output, or lies
around one; a directory, FIFO, socket or block device; a missing or unwritable folder. A
character device is written through; a symlink output writes its target. Inputs must be regular
files (:func:`check_input_file`): a FIFO or a device given as LOG would block or never end.

**Atomic replacement**: :func:`atomic_open` / :func:`atomic_path` write ``.NAME.XXXX.part``
beside the target and ``os.replace`` it on success; on any exception (signals included,
:func:`signals_as_interrupt`) the target is untouched. The new file keeps the mode of the file
it replaces, else ``0o666 & ~umask``. :func:`atomic_dir` swaps a whole folder in the same way.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import stat
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from northfinder.graph.errors import NorthfinderError

__all__ = ["check_outputs", "check_output_file", "check_input_file", "atomic_open",
           "atomic_path", "atomic_dir", "temp_beside", "commit_temp", "write_json",
           "signals_as_interrupt", "Interrupted"]

#: a file in an existing folder that marks it as a previous report (replaced as a whole)
REPORT_MARKER = "index.html"
#: the signals that abort a command like Ctrl-C (temporary files removed)
TERMINATING_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))
_RENAME_EXCHANGE = 2            #: renameat2 flag (Linux >= 3.15): swap two paths atomically
_AT_FDCWD = -100


class Interrupted(BaseException):
    """A terminating signal (SIGTERM, SIGHUP) as an exception.

    It unwinds like Ctrl-C, so every temporary file is removed, but it is not a
    KeyboardInterrupt: code that keeps a partial result on Ctrl-C (the sliding window, a
    simulation) does not catch it, and the command writes nothing.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


#: the last signal :func:`signals_as_interrupt` caught (None: none); an exception raised while
#: an extension module initialises replaces the KeyboardInterrupt, and the CLI reads this to
#: report it as the interruption it is
received_signal: int | None = None


# --------------------------------------------------------------------------------------------
# the guard
# --------------------------------------------------------------------------------------------
def _real(path: str | Path) -> str:
    return os.path.realpath(os.path.abspath(os.fspath(path)))


def _stat(path: str) -> os.stat_result | None:
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as e:
        raise NorthfinderError(f"cannot use {path}: {e.strerror or e}") from None


def check_input_file(flag: str, path: str | Path, *, bag_dir: bool = False) -> Path:
    """Refuse an input that is missing or not a regular file (FIFO, device, folder).

    Parameters
    ----------
    flag : str
        How the user named the input (``"LOG"``, ``"--calib"``), for the message.
    path : str or Path
        The input.
    bag_dir : bool
        Accept a bag folder: a rosbag2 or split ROS 1 folder that the foreign reader takes
        (returned as is; outputs inside it are refused), or a folder holding exactly one
        ``.mcap`` file (the file is checked).

    Returns
    -------
    Path
        ``path``, or the ``.mcap`` file inside a rosbag2 folder.
    """
    st = _stat(_real(path))
    if st is None:
        raise NorthfinderError(f"{flag} {path}: no such file")
    if stat.S_ISDIR(st.st_mode) and bag_dir:
        from northfinder.graph.io.foreign import is_foreign_log

        if is_foreign_log(path):        # a rosbag2 / split ROS 1 folder: read as a whole
            return Path(path)
        inside = sorted(Path(path).glob("*.mcap"))
        if len(inside) != 1:
            raise NorthfinderError(f"{flag} {path} is a directory with {len(inside)} .mcap "
                                   "files; pass one MCAP file")
        return check_input_file(flag, inside[0])
    if stat.S_ISDIR(st.st_mode):
        raise NorthfinderError(f"{flag} {path} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise NorthfinderError(f"{flag} {path} is not a regular file (a FIFO, socket or device "
                               "cannot be read twice or seeked): copy it to a file first")
    return Path(path)


def _inside(child: str, folder: str) -> bool:
    return child == folder or child.startswith(folder.rstrip(os.sep) + os.sep)


def _non_empty(folder: str) -> bool:
    with os.scandir(folder) as it:
        return any(True for _ in it)


def _check_one_output(flag: str, path: str, is_dir: bool) -> None:
    """Kind checks of one output: type, an existing writable folder."""
    real = _real(path)
    st = _stat(real)
    if st is not None:
        mode = st.st_mode
        if stat.S_ISCHR(mode) and not is_dir:
            return
        if is_dir and not stat.S_ISDIR(mode):
            raise NorthfinderError(f"{flag} {path} exists and is not a directory")
        if not is_dir and stat.S_ISDIR(mode):
            raise NorthfinderError(f"{flag} {path} is a directory: give a file name")
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise NorthfinderError(f"{flag} {path} is a special file (FIFO, socket or block "
                                   "device): refusing to replace it")
        if is_dir and _non_empty(real) and not os.path.exists(os.path.join(real, REPORT_MARKER)):
            raise NorthfinderError(f"{flag} {path} is a non-empty folder that is not a northfinder "
                                   f"report (no {REPORT_MARKER}); it would be replaced as a whole: "
                                   "choose a new or empty folder")
    parent = os.path.dirname(real)
    pst = _stat(parent)
    shown = os.path.dirname(os.path.abspath(path))
    if pst is None:
        raise NorthfinderError(f"{flag} {path}: the folder {shown} does not exist (create it first)")
    if not stat.S_ISDIR(pst.st_mode):
        raise NorthfinderError(f"{flag} {path}: {shown} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise NorthfinderError(f"{flag} {path}: the folder {parent} is not writable")


def check_outputs(inputs: Mapping[str, str | Path | None], outputs: Mapping[str, str | Path | None],
                  *, dir_outputs: tuple[str, ...] = ()) -> None:
    """Refuse outputs that would destroy an input or each other (see the module docstring).

    Parameters
    ----------
    inputs : mapping
        Flag (``"LOG"``, ``"--imu"``...) -> path of every file the command reads; ``None``
        values (option not given) are skipped. Names that are not files (``--imu navgrade``)
        are skipped too.
    outputs : mapping
        Flag -> path of every output; ``None`` skipped. An input that is a folder (a bag)
        protects everything inside it.
    dir_outputs : tuple of str
        The flags of ``outputs`` that name a folder (written with :func:`atomic_dir`).

    Raises
    ------
    NorthfinderError
        With a one-line message naming the offending flags.
    """
    ins: list[tuple[str, str, os.stat_result | None]] = []
    for flag, p in inputs.items():
        if p is None:
            continue
        real = _real(p)
        ist = _stat(real)
        if ist is not None and not stat.S_ISREG(ist.st_mode):
            # a FIFO or device would block: refuse now (a bag folder is fine as a LOG)
            check_input_file(flag, p, bag_dir=flag == "LOG")
        ins.append((flag, real, ist))
    outs: list[tuple[str, str, os.stat_result | None, bool]] = []
    for flag, p in outputs.items():
        if p is None:
            continue
        is_dir = flag in dir_outputs
        if not os.fspath(p):
            raise NorthfinderError(f"{flag}: empty output path")
        real = _real(p)
        st = _stat(real)
        if st is not None and stat.S_ISCHR(st.st_mode) and not is_dir:
            continue                      # written through; two of them do not clash
        for iflag, ireal, ist in ins:
            same_inode = (st is not None and ist is not None
                          and (st.st_dev, st.st_ino) == (ist.st_dev, ist.st_ino))
            in_bag = ist is not None and stat.S_ISDIR(ist.st_mode) and _inside(real, ireal)
            if ireal == real or same_inode or in_bag or (is_dir and _inside(ireal, real)):
                kind = "log" if iflag == "LOG" else "file"
                if is_dir and ireal != real:
                    raise NorthfinderError(f"{flag} {p} contains the input {iflag} "
                                           f"{inputs[iflag]}: replacing the folder would "
                                           f"overwrite the input {kind}; choose another folder")
                raise NorthfinderError(f"{flag} {p} is the input {iflag} {inputs[iflag]}: it would "
                                       f"overwrite the input {kind}; choose another output path")
        for oflag, oreal, ost, odir in outs:
            same_inode = (st is not None and ost is not None
                          and (st.st_dev, st.st_ino) == (ost.st_dev, ost.st_ino))
            if oreal == real or same_inode or (odir and _inside(real, oreal)) \
                    or (is_dir and _inside(oreal, real)):
                raise NorthfinderError(f"{flag} {p} and {oflag} {outputs[oflag]} are the same "
                                       "output or one is inside the other; give each its own path")
        _check_one_output(flag, os.fspath(p), is_dir)
        outs.append((flag, real, st, is_dir))


# --------------------------------------------------------------------------------------------
# atomic writes
# --------------------------------------------------------------------------------------------
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_mode(target: str, default: int) -> int:
    """Permission bits for a file or folder that will replace ``target``."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        return default & ~_umask()


@contextlib.contextmanager
def _signals_blocked() -> Iterator[None]:
    """Defer Ctrl-C / SIGTERM / SIGHUP while a few renames run (never half-swapped)."""
    sigs = {signal.SIGINT, *TERMINATING_SIGNALS}
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _is_char_device(path: str) -> bool:
    st = _stat(path)
    return st is not None and stat.S_ISCHR(st.st_mode)


def check_output_file(path: str | Path, flag: str = "output") -> None:
    """The kind checks of one file output (no inputs to compare with): refuse a directory, a
    FIFO, a socket or a block device, and a folder that does not exist or is not writable;
    a character device passes (written through). For writers used from Python."""
    if not os.fspath(path):
        raise NorthfinderError(f"{flag}: empty output path")
    _check_one_output(flag, os.fspath(path), False)


def temp_beside(path: str | Path, suffix: str = "") -> str:
    """Create an empty temporary ``.NAME.XXXX[suffix].part`` file in the folder of ``path``
    (which must exist) and return its name."""
    real = _real(path)
    folder = os.path.dirname(real)
    if not os.path.isdir(folder):
        raise NorthfinderError(f"output folder {os.path.dirname(os.path.abspath(path))} does "
                               "not exist (create it first)")
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(real)}.", suffix=suffix + ".part",
                               dir=folder)
    os.close(fd)
    return tmp


def commit_temp(tmp: str | Path, path: str | Path) -> None:
    """Put the finished temporary file ``tmp`` in place of ``path``, signals deferred.

    A character device (``/dev/null``) is written through and the device stays; anything else
    is replaced by ``os.replace`` with the mode of the file it replaces, else
    ``0o666 & ~umask``. A FIFO, socket or block device is refused (never replaced).
    """
    real = _real(path)
    st = _stat(real)
    with _signals_blocked():
        if st is not None and stat.S_ISCHR(st.st_mode):
            with open(tmp, "rb") as src, open(real, "wb") as dst:
                shutil.copyfileobj(src, dst)
            os.unlink(tmp)
            return
        if st is not None and not (stat.S_ISREG(st.st_mode)):
            raise NorthfinderError(f"{path} is not a regular file (a directory, FIFO, socket or "
                                   "block device): refusing to replace it")
        os.chmod(tmp, _new_mode(real, 0o666))
        os.replace(tmp, real)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """A temporary path beside ``path`` for writers that open files by name; on clean exit it
    replaces ``path`` (see :func:`commit_temp`)."""
    tmp = temp_beside(path, suffix)
    try:
        yield Path(tmp)
        commit_temp(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file for writing; on clean exit it replaces ``path`` atomically.

    A character device (``/dev/null``) is opened and written directly. The folder of ``path``
    must exist.
    """
    real = _real(path)
    if _is_char_device(real):
        with open(real, mode) as fh:
            yield fh
        return
    with atomic_path(path) as tmp:
        with open(tmp, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def _exchange(a: str, b: str) -> bool:
    """Swap two paths in one step (Linux renameat2); False where that is unavailable."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """A temporary folder beside ``path``; on clean exit it replaces the folder ``path`` whole.

    An existing folder is swapped out in one step where the system allows it (else two renames
    with signals deferred) and then removed; on an exception the temporary folder is removed
    and ``path`` is untouched.
    """
    real = _real(path)
    parent = os.path.dirname(real)
    if not os.path.isdir(parent):
        raise NorthfinderError(f"output folder {os.path.dirname(os.path.abspath(path))} does "
                               "not exist (create it first)")
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(real)}.", suffix=".part", dir=parent)
    try:
        yield Path(tmp)
        os.chmod(tmp, _new_mode(real, 0o777))
        with _signals_blocked():
            if not os.path.isdir(real):
                os.rename(tmp, real)
                return
            if not _exchange(tmp, real):
                old = tmp + ".old"
                os.rename(real, old)
                os.rename(tmp, real)
                os.rename(old, tmp)
        shutil.rmtree(tmp, ignore_errors=True)       # now the previous folder
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    with atomic_open(path, "w") as fh:
        json.dump(obj, fh, indent=2, default=json_default)
        fh.write("\n")


def json_default(o: Any) -> Any:
    """numpy arrays and scalars as JSON lists / numbers (``json.dump``'s ``default``)."""
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --------------------------------------------------------------------------------------------
# signals
# --------------------------------------------------------------------------------------------
def _raise_interrupted(signum: int, frame: Any) -> None:
    global received_signal
    received_signal = signum
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


@contextlib.contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """While active, Ctrl-C raises KeyboardInterrupt and SIGTERM / SIGHUP raise
    :class:`Interrupted`, so both clean up temporary files; each signal is recorded in
    :data:`received_signal`. A no-op outside the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, *TERMINATING_SIGNALS)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
