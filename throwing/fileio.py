"""Motion and result files (.npz), written atomically, read with validation; the one output-path
check, the one npz loader, the one JSON writer.

A MOTIONS file holds ``theta_init`` (N, 3) and ``weights`` (N, 3, J), float, radians;
any other arrays (``target``, ``z``, ...) are carried along. Metadata is stored as a
JSON string under ``meta``.

Outputs (:func:`check_output`, used by every subcommand before any work): an output may not be
one of the command's inputs, an existing non-regular file (a device such as /dev/null, a FIFO, a
socket, a directory), a name longer than the file system allows, or in a directory that cannot
be written. An output that is a symlink is written *through*: its regular target is replaced
atomically and the link stays. :func:`atomic_write` writes to a temporary name beside the
target and renames it into place; on any error or interrupt (SIGINT, and SIGTERM, which the CLI
turns into an interrupt) the temporary file is removed. :func:`write_bytes` writes bytes made in
memory that way (what a library would otherwise write, and fail to report, itself). Inside
:func:`outputs_together` every atomic write is staged and the outputs land together, at the end,
or not at all.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import fcntl
import json
import math
import os
import re
import stat
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import UserError, WriteError
from .spec import DEFAULT_SPEC, TaskSpec

#: Longest part of the output name kept in its temporary name (so a legal name always has a legal
#: temporary name: '.' + 64 + '.' + 8 random + '.tmp' + suffix).
_TMP_NAME_KEEP = 64


# ------------------------------------------------------------------ memory
def human_bytes(n: float) -> str:
    """1536 -> '1.5 KiB'."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} EiB"  # pragma: no cover


def available_memory() -> int:
    """Bytes of memory a command may use: THROWING_MEMORY_LIMIT if set, else MemAvailable."""
    from .environment import memory_limit

    limit = memory_limit()
    if limit is not None:
        return limit
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 1 << 62


#: Allocations up to this size are not checked against MemAvailable (reading /proc/meminfo for every
#: population of 64 cost a search 8 % of its simulation time); THROWING_MEMORY_LIMIT still applies.
UNCHECKED_BYTES = 16 * 1024 * 1024


def check_memory(nbytes, what: str):
    """UserError (before allocating) when `what` would need more than the available memory."""
    from .environment import memory_limit

    if nbytes <= UNCHECKED_BYTES and memory_limit() is None:
        return
    avail = available_memory()
    if nbytes > avail:
        raise UserError(f"{what} would need {human_bytes(nbytes)} of memory, more than the "
                        f"{human_bytes(avail)} available")


# ------------------------------------------------------------------ outputs
def _name_max(directory) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _probe_writable(directory: Path, what: str):
    """Create and remove a file in `directory` (os.access says yes to root on read-only mounts)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".throwing-probe-", dir=directory)
    except OSError as e:
        raise UserError(f"{what}: the folder {directory} is not writable ({e.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    try:
        st = os.statvfs(directory)
        if st.f_bavail * st.f_frsize == 0:
            raise UserError(f"{what}: the folder {directory} has no free space")
    except OSError:  # pragma: no cover - statvfs unsupported
        pass


def _same_file(a, b) -> bool:
    try:
        return os.path.realpath(a) == os.path.realpath(b) or (
            os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b))
    except OSError:  # pragma: no cover
        return False


def same_file(a, b) -> bool:
    """Whether paths `a` and `b` name one file (the same real path, or the same file under two names);
    either may not exist yet."""
    return _same_file(a, b)


def _path_max() -> int:
    try:
        return os.pathconf("/", "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):  # pragma: no cover - not POSIX
        return 4096


def _plain_path(path, what) -> Path:
    if "\0" in str(path) or not str(path):
        raise UserError(f"{what} path {str(path)!r} is not a usable file name")
    if len(os.fsencode(os.path.abspath(str(path)))) >= _path_max():
        raise UserError(f"{what} path {str(path)[:40]}... is too long ({len(os.fsencode(os.path.abspath(str(path))))} "
                        f"bytes; the system allows {_path_max() - 1})")
    return Path(path)


def check_output(path, inputs=(), what="output", extra_suffixes=()) -> Path:
    """The one output-path check, before any work; returns the path to write (a symlink resolved
    to its target). `inputs`: the command's input paths (None entries are skipped);
    `extra_suffixes`: files the command also writes beside the output (e.g. '.partial.npz')."""
    if isinstance(path, str) and path.endswith(("/", os.sep)):  # Path() would drop the slash
        raise UserError(f"{what} {path!r} names a folder; give a file name")
    path = _plain_path(path, what)
    real = Path(os.path.realpath(path))
    for inp in inputs:
        if inp is not None and _same_file(real, inp):
            raise UserError(f"{what} {path} is also an input of this command ({inp}); choose another path")
    if os.path.lexists(real):
        mode = os.stat(real).st_mode if os.path.exists(real) else 0
        if stat.S_ISDIR(mode):
            raise UserError(f"{what} {path} is a directory")
        if os.path.exists(real) and not stat.S_ISREG(mode):
            raise UserError(f"{what} {path} exists and is not a regular file (a device, FIFO or socket); "
                            "choose another path")
    parent = real.parent
    if not parent.is_dir():
        link = f" (where the symlink {path} points)" if os.path.islink(path) else ""
        raise UserError(f"{what} directory {parent if link else path.parent}{link} does not exist")
    limit = _name_max(parent)
    for name in [real.name] + [real.name + s for s in extra_suffixes]:
        if len(os.fsencode(name)) > limit:
            raise UserError(f"{what} name {name[:40]}... is too long ({len(os.fsencode(name))} bytes; "
                            f"the file system allows {limit})")
    _probe_writable(parent, what)
    return real


def check_writable(path, inputs=()) -> Path:
    """Alias of :func:`check_output` (older name)."""
    return check_output(path, inputs)


def check_output_dir(path, inputs=(), what="output", names=()) -> Path:
    """The output check for a folder (--out-dir, RUN_DIR): an existing directory, or a new one in an
    existing directory; either way writable; the files `names` it will hold pass
    :func:`check_output` (against `inputs` too) and are not symbolic links: a file a command names
    inside its folder is written there, never through a link to somewhere else (a single output
    the user names, ``--out LINK``, is written through). Creates nothing."""
    path = _plain_path(path, what)
    for name in names:
        if len(os.fsencode(name)) > _name_max(path if path.is_dir() else path.parent):
            raise UserError(f"{what} name {name[:40]}... is too long")
        if path.is_dir():
            if os.path.islink(path / name):
                raise UserError(f"{what} {path}: its {name} is a symbolic link; the command writes its files in "
                                "the folder itself, never through a link (remove the link)")
            check_output(path / name, inputs, what)
    for inp in inputs:
        if inp is not None and _same_file(path, inp):
            raise UserError(f"{what} {path} is also an input of this command ({inp}); choose another path")
    if path.exists():
        if not path.is_dir():
            raise UserError(f"{what} {path} exists and is not a directory")
        _probe_writable(path, what)
        return path
    parent = path.parent
    if not parent.is_dir():
        raise UserError(f"{what} directory {parent} does not exist")
    if len(os.fsencode(path.name)) > _name_max(parent):
        raise UserError(f"{what} name {path.name[:40]}... is too long")
    _probe_writable(parent, what)
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, write_fn, suffix=""):
    """Call write_fn(tmp_path) and move the result into place; never leaves a partial or a
    temporary file. A symlink is written through (its target is replaced). OSError (disk full,
    read-only, a file-size limit) becomes a one-line UserError. Inside :func:`outputs_together`
    the finished temporary file is staged and moved into place when the block ends; inside
    :func:`outputs_in` a link among the folder's files is refused."""
    _check_not_a_link_in_a_folder(path)
    try:
        real = check_output(path)
    except WriteError:
        raise
    except UserError as e:  # an output refused here is a write error (never taken for a bad input)
        raise WriteError(str(e)) from None
    stage = _STAGE.get()
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name[:_TMP_NAME_KEEP]}.", suffix=".tmp" + suffix,
                                   dir=real.parent)
        os.close(fd)
        write_fn(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file normal permissions
        if stage is not None:
            stage.add(tmp, real, path)
        else:
            os.replace(tmp, real)
        tmp = None
    except OSError as e:
        raise WriteError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return Path(path)


def write_all(path, data: bytes):
    """Write `data` to a new file at `path`, unbuffered, every byte or an OSError (EFBIG under a
    file-size limit, ENOSPC, EIO): no buffer is left to fail later in a destructor, where Python can
    only print "Exception ignored"."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            if n <= 0:  # pragma: no cover - a regular file writes at least a byte or raises
                raise OSError(errno.EIO, "short write")
            view = view[n:]
    finally:
        os.close(fd)


def write_bytes(path, data: bytes, suffix=""):
    """Write bytes made in memory (an encoded image, a serialised checkpoint) to `path` atomically
    (:func:`atomic_write`, :func:`write_all`): a write error is a one-line UserError, the old file
    stays."""
    return atomic_write(path, lambda tmp: write_all(tmp, data), suffix=suffix)


class _Staged:
    """The outputs of an :func:`outputs_together` block: finished temporary files and their targets."""

    def __init__(self):
        self.items = {}  # real target -> (temporary file, the path as the caller named it)

    def add(self, tmp, real, shown):
        old = self.items.pop(str(real), None)
        if old is not None:  # the same output written twice in the block: the later one lands
            with contextlib.suppress(OSError):
                os.unlink(old[0])
        self.items[str(real)] = (tmp, shown)

    def discard(self):
        for tmp, _ in self.items.values():
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self.items.clear()

    def commit(self):
        try:
            while self.items:
                real, (tmp, shown) = next(iter(self.items.items()))
                try:
                    os.replace(tmp, real)
                except OSError as e:
                    raise WriteError(f"cannot write {shown}: {e.strerror or e}") from None
                del self.items[real]
        finally:
            self.discard()


_STAGE: contextvars.ContextVar = contextvars.ContextVar("throwing_staged_outputs", default=None)


@contextlib.contextmanager
def outputs_together():
    """Several outputs that land together or not at all: every :func:`atomic_write` (and so
    :func:`save_npz`, :func:`save_json`, :func:`save_text`, :func:`write_bytes`) inside the block
    writes its temporary file as usual, and all of them are moved into place when the block ends
    without an error; on an error or an interrupt every temporary file is removed and every old
    output stays as it was. (A file written in the block is not in place until the block ends; an
    inner block joins the outer one.)

        with fileio.outputs_together():
            fileio.save_npz(out, ...)
            plots.convergence(..., plot)
    """
    outer = _STAGE.get()
    if outer is not None:
        yield outer
        return
    stage = _Staged()
    token = _STAGE.set(stage)
    try:
        yield stage
    except BaseException:
        _STAGE.reset(token)
        stage.discard()
        raise
    _STAGE.reset(token)
    stage.commit()


def written(path) -> Path:
    """Where the newest content of `path` is: inside :func:`outputs_together` the staged temporary
    file of an output written in the block (it is moved into place when the block ends), else `path`."""
    stage = _STAGE.get()
    item = None if stage is None else stage.items.get(os.path.realpath(path))
    return Path(item[0]) if item else Path(path)


#: The folders of the :func:`outputs_in` blocks that are open (their real paths).
_FOLDERS: contextvars.ContextVar = contextvars.ContextVar("throwing_output_folders", default=())


@contextlib.contextmanager
def outputs_in(folder, made=None):
    """A command's files in its output `folder`, together or not at all (:func:`outputs_together`):
    the folder (and any parent it needs) is made where absent and removed again, with what the block
    put there, on an error or an interrupt; inside the block a file of the folder that is a symbolic
    link is refused, never written through (a file the user names on its own, ``--out LINK``, is).
    `made`: the topmost folder above `folder` that the caller made for these outputs (removed too).

        with fileio.outputs_in(out_dir) as out:
            fileio.save_json(out / "a.json", ...)
            plots.figure(..., out / "a.png")
    """
    import shutil

    folder = Path(folder)
    top = made or next((p for p in reversed([folder, *folder.parents]) if not os.path.lexists(p)), None)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot make {folder}: {e.strerror or e}") from None
    token = _FOLDERS.set(_FOLDERS.get() + (os.path.realpath(folder),))
    try:
        with outputs_together():
            yield folder
    except BaseException:
        if top is not None:
            shutil.rmtree(top, ignore_errors=True)
        raise
    finally:
        _FOLDERS.reset(token)


def _check_not_a_link_in_a_folder(path):
    """UserError where `path` is a symbolic link in the folder of an open :func:`outputs_in` block."""
    if os.path.islink(path) and os.path.realpath(Path(path).parent) in _FOLDERS.get():
        raise WriteError(f"{path} is a symbolic link; the command writes its files in {Path(path).parent} itself, "
                        "never through a link (remove the link)")


def check_parent_folder(path, what="output"):
    """UserError (one line) where the folder that should hold `path` cannot: its nearest existing
    ancestor is a file (``d.npz/sub``: "d.npz is not a directory", rather than "does not exist")."""
    for p in Path(path).parents:  # as the caller named them (d.npz, not /abs/d.npz)
        if os.path.lexists(p):
            if not p.is_dir():
                raise UserError(f"{what} {path}: {p} is not a directory")
            return


#: What a lock file may hold (a PID and a newline, or nothing yet) and its largest size.
_LOCK_TEXT = re.compile(rb"\s*(\d{1,12}\s*)?")
_LOCK_MAX_BYTES = 32


@contextlib.contextmanager
def output_lock(path):
    """Hold ``PATH.lock`` (an flock, with this process's PID in it) while a long job writes `path`;
    a second job on the same output gets a UserError naming the first one's PID."""
    lock = Path(str(os.path.realpath(path)) + ".lock")
    while True:
        try:
            # never through a symlink (its target would get our PID) nor into a FIFO (it would hang)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
        except OSError as e:
            why = "it is a symlink" if e.errno == errno.ELOOP else e.strerror
            raise UserError(f"cannot use the lock file {lock}: {why}") from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
            raise UserError(f"the lock file {lock} exists and is not a regular file; remove it")
        # A lock file holds a PID and nothing else, and has one name: anything else there is somebody's
        # file (a dataset named run.lock, a hard link to an input), which truncating would destroy.
        head = os.pread(fd, _LOCK_MAX_BYTES + 1, 0)
        if st.st_nlink > 1 or len(head) > _LOCK_MAX_BYTES or not _LOCK_TEXT.fullmatch(head):
            os.close(fd)
            raise UserError(f"{lock} exists and is not a lock file of this project (it would be overwritten); "
                            "move it away or choose another output")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                other = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise UserError(f"another run (PID {other}) is writing {path} (lock file {lock}); wait for it "
                            "to finish or stop it") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed the file between our open and flock: take the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


# ------------------------------------------------------------------ JSON
def plain(obj):
    """`obj` with numpy scalars / arrays as Python values and NaN / +-inf as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return plain(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_text(obj, indent=2) -> str:
    """The one JSON writer (stdout --json, .json files, npz meta): never NaN / Infinity (null)."""
    return json.dumps(plain(obj), indent=indent, allow_nan=False)


def save_npz(path, meta: dict | None = None, compress: bool = False, **arrays):
    """Atomically write arrays (and a JSON `meta` dict) to an .npz file (zip-deflated with `compress`)."""
    if meta is not None:
        arrays["meta"] = np.array(json_text(meta, indent=None))

    def write(tmp):
        with open(tmp, "wb") as f:
            (np.savez_compressed if compress else np.savez)(f, **arrays)

    return atomic_write(path, write)


#: Largest JSON file the project reads (run files, reports' inputs, certificates) [bytes].
MAX_JSON_BYTES = 256 * 1024 * 1024
#: Largest torch file (checkpoint, training state) read: far beyond any this project writes.
MAX_TORCH_BYTES = 4 * 1024 ** 3


def read_regular(path, what="file", max_bytes=MAX_JSON_BYTES) -> bytes:
    """The bytes of the regular file at `path`: the one check before reading any file a user names.
    UserError (one line) where it is missing or unreadable, not a regular file (a FIFO would hang
    the reader, /dev/zero would never end, a folder fails) or larger than `max_bytes`."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise UserError(f"{what} {path} is not a regular file")
        # O_NONBLOCK: a FIFO swapped in after the stat opens at once (and is refused below) instead of hanging
        with open(path, "rb", opener=lambda p, flags: os.open(p, flags | os.O_NONBLOCK)) as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise UserError(f"{what} {path} is not a regular file")
            if st.st_size > max_bytes:
                raise UserError(f"{what} {path} is {human_bytes(st.st_size)}, more than a {what} can be "
                                f"({human_bytes(max_bytes)})")
            data = f.read(min(st.st_size, max_bytes) + 1)  # what it holds, not the bound
    except OSError as e:
        raise UserError(f"{what} {path} cannot be read: {e.strerror}") from None
    if len(data) > max_bytes:  # it grew past the bound while being read
        raise UserError(f"{what} {path} is more than a {what} can be ({human_bytes(max_bytes)})")
    return data


def load_json(path, what="JSON file"):
    """The parsed JSON at `path` (:func:`read_regular`, at most :data:`MAX_JSON_BYTES`); UserError
    (one line) where it cannot be read or is not JSON."""
    data = read_regular(path, what, MAX_JSON_BYTES)
    try:
        return json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        raise UserError(f"{what} {path} is not valid JSON ({type(e).__name__})") from None


def load_torch(path, what="checkpoint", data: bytes | None = None):
    """A torch file read with ``weights_only=True`` (a pickle that would run code is refused) after
    :func:`read_regular` (at most :data:`MAX_TORCH_BYTES`): the one way this project reads torch
    files. `data`: its bytes, already read that way (e.g. to check a hash first: what was checked is
    what is loaded). UserError (one line) where it cannot be read or is not such a file."""
    import io

    import torch

    if data is None:
        data = read_regular(path, what, MAX_TORCH_BYTES)
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a user error here
        raise UserError(f"{what} {path} is corrupt or unreadable ({e.__class__.__name__})") from None


def save_json(path, obj):
    return save_text(path, json_text(obj) + "\n")


def save_text(path, text: str):
    """Write `text` (UTF-8) to `path` atomically (:func:`atomic_write`)."""

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    return atomic_write(path, write)


# ------------------------------------------------------------------ the npz loader
#: What reading a damaged zip or .npy member can raise (zipfile: NotImplementedError for an unknown
#: compression or version, RuntimeError for an encrypted member).
_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, SyntaxError, TypeError, KeyError,
                NotImplementedError, RuntimeError, OverflowError, MemoryError)
def _read_header(f):
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(f)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(f)
    return np.lib.format._read_array_header(f, version)  # (3, 0): utf-8 header, no public reader


def _check_members(path, what):
    """Every member of the zip is an .npy array of a plain dtype whose data is really there, and all of
    them fit in memory: checked from the headers, before anything is allocated."""
    total = 0
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            key = info.filename.removesuffix(".npy")
            if not info.filename.endswith(".npy"):
                raise UserError(f"{what} {path}: member '{info.filename}' is not an array")
            try:
                with z.open(info) as f:
                    shape, _, dtype = _read_header(f)
                    header = f.tell()
            except _READ_ERRORS as e:
                raise UserError(f"{what} {path}: array '{key}' is corrupt ({e.__class__.__name__})") from None
            if dtype.hasobject:
                raise UserError(f"{what} {path}: array '{key}' holds Python objects (never loaded: a pickle "
                                "could run code)")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes > info.file_size - header:
                raise UserError(f"{what} {path}: array '{key}' claims shape {tuple(shape)}, which would need "
                                f"{human_bytes(nbytes)} of memory, but the file holds "
                                f"{human_bytes(max(info.file_size - header, 0))} of it (corrupt or truncated)")
            total += nbytes
    check_memory(total, f"reading {what} {path}")


def load_npz(path, what="file") -> dict:
    """All arrays of an .npz file as a dict (``meta`` decoded to a dict); UserError on any problem:
    not a zip, a member that is not a plain array, a header claiming more data than the file holds
    or more memory than there is (checked before allocating), a ``meta`` that is no JSON object."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{what} {path} does not exist")
    if not path.is_file():
        raise UserError(f"{what} {path} is not a regular file")
    try:
        is_zip = zipfile.is_zipfile(path)
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as e:
        raise UserError(f"{what} {path} cannot be read ({e.strerror})") from None
    if not is_zip:
        hint = "; it is a .npy file" if magic == b"\x93NUMPY" else ""
        raise UserError(f"{what} {path} is not an .npz file (not a readable zip archive{hint})")
    try:
        _check_members(path, what)
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except UserError:
        raise
    except _READ_ERRORS as e:
        raise UserError(f"{what} {path} is not a readable .npz file ({e.__class__.__name__})") from None
    if "meta" in data:
        m = data["meta"]
        if m.ndim != 0 or m.dtype.kind != "U":
            raise UserError(f"{what} {path}: 'meta' must be a JSON string")
        try:
            data["meta"] = json.loads(str(m))
        except (json.JSONDecodeError, RecursionError):
            raise UserError(f"{what} {path}: 'meta' is not valid JSON") from None
        if not isinstance(data["meta"], dict):
            raise UserError(f"{what} {path}: 'meta' must be a JSON object, got {type(data['meta']).__name__}")
    return data


def array(data: dict, key: str, where: str, shape=None, finite=True, required=True):
    """data[key] as float64, checked: a real number array (no strings, bools, objects), of `shape`
    (a tuple with None for any length), finite. None when absent and not `required`."""
    if key not in data:
        if required:
            raise UserError(f"{where} has no '{key}' array")
        return None
    a = np.asarray(data[key])
    if a.dtype.kind not in "fiu":
        raise UserError(f"{where}: '{key}' must be a number array, got dtype {a.dtype}")
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape))):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise UserError(f"{where}: '{key}' must have shape {want}, got {a.shape}")
    a = a.astype(np.float64)
    if finite and not np.isfinite(a).all():
        raise UserError(f"{where}: '{key}' contains non-finite values")
    return a


def check_motions(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, where="motions"):
    """Validate motion arrays; returns float64 copies. Raises UserError naming the problem."""
    for name, arr in (("theta_init", theta_init), ("weights", weights)):
        if not np.issubdtype(np.asarray(arr).dtype, np.floating):
            raise UserError(f"{where}: '{name}' must be a float array, got dtype {np.asarray(arr).dtype}")
    d = {"theta_init": theta_init, "weights": weights}
    theta_init = array(d, "theta_init", where, (None, spec.n_joints), finite=False)
    weights = array(d, "weights", where, (len(theta_init), spec.n_joints, spec.n_primitives), finite=False)
    for name, arr in (("theta_init", theta_init), ("weights", weights)):
        if not np.isfinite(arr).all():
            raise UserError(f"{where}: '{name}' contains non-finite values")
    return theta_init, weights


def load_motions(path, spec: TaskSpec = DEFAULT_SPEC):
    """Read a MOTIONS file: returns (theta_init (N, 3), weights (N, 3, J), all arrays dict)."""
    data = load_npz(path, "motions file")
    for key in ("theta_init", "weights"):
        if key not in data:
            raise UserError(f"motions file {path} has no '{key}' array")
    th, w = check_motions(data["theta_init"], data["weights"], spec, where=f"motions file {path}")
    return th, w, data


def flatten(theta_init, weights):
    """(N, 3) + (N, 3, J) -> (N, 3 + 3 J) motion vectors."""
    return np.concatenate([theta_init, weights.reshape(len(weights), -1)], axis=1)


def unflatten(x, spec: TaskSpec = DEFAULT_SPEC):
    """(N, 3 + 3 J) motion vectors -> theta_init (N, 3), weights (N, 3, J)."""
    x = np.asarray(x)
    return x[:, : spec.n_joints], x[:, spec.n_joints:].reshape(len(x), spec.n_joints, spec.n_primitives)
