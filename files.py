"""Files and streams: the one writer and reader every module of the project uses.

Read in this order:

1. Writing: :func:`atomic_write` (a temporary file of a name only this program makes, then a rename),
   :func:`write_text`, :func:`write_json` (strict JSON: NaN and infinities are written as null) and
   :func:`save_npz`; :func:`remove_stale_tmp` removes what an interrupted write left, and only that.
2. Reading back: :func:`read_json`, and keyed files. A file the program reads back (a checkpoint, a
   training log, an evaluation, a saved study) carries the key it was written for and a checksum of its
   content (:func:`write_keyed_json`, :func:`save_keyed_npz`); :func:`read_keyed_json` and
   :func:`load_keyed_npz` raise :class:`StaleFile` when the key, the checksum or the structure does not
   match, and the caller recomputes the file with a one-line warning. Never used silently, never a traceback.
   The checksum catches damage, a file copied over another and an edit by hand; not a forgery: whoever edits a
   file and writes its checksum again (these functions are public) is not detected. It is not a signature.
   Every read is bounded before it starts: :func:`open_regular` (a FIFO or a device is refused, never waited
   on), :func:`parse_json` (depth and integer size) and :func:`read_npz`, the one reader of an .npz
   (:func:`check_npz_members`: the sizes its zip and its headers declare), so a file made to exhaust memory
   or the stack is unusable like a damaged one.
3. Output folders: :func:`out_folder_problem` refuses a folder that holds files this program did not
   write, unless told to, and leaves :data:`MARKER` in the folders it writes.
4. Closed pipes: :func:`guard_streams` lets ``python reproduce.py | head -1`` finish its work and end
   quietly with the status of a program stopped by SIGPIPE (``> /dev/full``: status 1, one line).
5. Stops: :class:`signals_held` holds Ctrl-C, SIGTERM and SIGHUP while a run spawns its processes,
   :func:`raise_terminated` makes SIGTERM and SIGHUP stop a run as Ctrl-C does (:class:`Terminated`), and
   :func:`init_child` makes every process a run spawns end with it, however it ends.
6. :func:`code_hash`: what names a training or an evaluation after the code that made it.

It imports nothing of the project, so that every module (agents.py included) can use it.
"""
from __future__ import annotations

import ast
import dataclasses
import errno
import hashlib
import json
import math
import os
import re
import secrets
import signal
import sys
import threading
import time

import numpy as np

# ---------------------------------------------------------------------------
# 1. Writing: atomically, strictly
# ---------------------------------------------------------------------------
TMP_SUFFIX = ".hvac-hrl.tmp"     # atomic_write's temporaries: ".<file name>.<8 hex digits>.hvac-hrl.tmp"
TMP_PATTERN = re.compile(r"^\..+\.[0-9a-f]{8}" + re.escape(TMP_SUFFIX) + "$")
# The errors of a file that cannot be written, as opposed to a bug: a full disk, a read-only or forbidden
# folder, a quota, a file too big, a failing device. A command ends on one of them with cannot_write's line.
WRITE_ERRORS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EFBIG, errno.EIO}


def cannot_write(error: OSError, out: str, kept: str) -> str:
    """The one line a command ends with when it cannot write a file (``error.errno`` in WRITE_ERRORS): the
    file (the one an atomic write's temporary was for; ``out`` if the error names none), why, and ``kept``,
    what was saved before it."""
    path = error.filename or out
    folder, name = os.path.split(str(path))
    if TMP_PATTERN.match(name):
        path = os.path.join(folder, name[1:].rsplit(".", 3)[0])
    return (f"error: cannot write {path} ({error.strerror or error}); every file written before it is kept "
            f"({kept}): make room or choose another --out, and rerun the same command to resume")
STALE_TMP_S = 60.0               # s: an own temporary older than this is debris of an interrupted run


def _temporary_name(folder: str, name: str) -> str:
    return os.path.join(folder, f".{name}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def atomic_write(path: str, write) -> None:
    """Write ``path`` all at once: ``write(tmp_path)`` fills a temporary file, then it is renamed
    over ``path``.

    A reader sees the old file or the new one, never half of one. The temporary file,
    ".<basename>.<8 hex digits>.hvac-hrl.tmp" in the same folder (so the rename stays on one file system;
    :data:`TMP_PATTERN`, a name nobody else makes, so :func:`remove_stale_tmp` never touches another
    program's file), is created with mode 0o666 less the user's umask, the mode any ordinary new file
    gets, and is removed if ``write`` or the rename raises anything, KeyboardInterrupt included.

    Args:
        path: the file to write; its folder is created if missing.
        write: callable(tmp_path) that writes the whole content to tmp_path (it may reopen it).
    """
    folder, name = os.path.split(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    while True:
        tmp = _temporary_name(folder, name)
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))   # the umask applies here
            break
        except FileExistsError:
            continue
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def remove_stale_tmp(*folders) -> int:
    """Delete the temporaries :func:`atomic_write` left in ``folders`` when a run was interrupted: only
    files whose names match :data:`TMP_PATTERN`, older than :data:`STALE_TMP_S` (live writes are spared).
    Returns how many were removed."""
    removed = 0
    for folder in folders:
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            path = os.path.join(folder, name)
            if TMP_PATTERN.match(name) and os.path.isfile(path) and not os.path.islink(path) \
                    and time.time() - os.path.getmtime(path) > STALE_TMP_S:
                os.remove(path)
                removed += 1
    return removed


def write_text(path: str, text: str):
    """``text`` to ``path``, atomically."""
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
    atomic_write(path, write)


def strict_json(value):
    """``value`` made strict JSON: NaN and infinite floats become None (``null``), NumPy scalars and arrays
    Python numbers and lists, tuples lists, dataclasses dicts. ``json.dump(strict_json(x), f,
    allow_nan=False)`` writes a file that jq, JavaScript's JSON.parse and every other strict reader accept
    (a bare ``NaN`` is not JSON)."""
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return strict_json(dataclasses.asdict(value))
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, (str, int)):
        return value
    return str(value)


def json_text(data, indent: int | None = 1) -> str:
    """The strict JSON text :func:`write_json` writes (ends with a newline)."""
    return json.dumps(strict_json(data), indent=indent, allow_nan=False) + "\n"


def write_json(path: str, data, indent: int | None = 1):
    """Strict JSON (see :func:`strict_json`), written atomically."""
    write_text(path, json_text(data, indent))


def nan_for_null(value, none_fields=(), key=None):
    """What :func:`write_json` wrote, with NaN back where it wrote null for a number, except under the
    keys of ``none_fields``, whose null means "none"."""
    if isinstance(value, dict):
        return {k: nan_for_null(v, none_fields, k) for k, v in value.items()}
    if isinstance(value, list):
        return [float("nan") if v is None else nan_for_null(v, none_fields) for v in value]
    return float("nan") if value is None and key not in none_fields else value


def read_json(path: str, none_fields=()):
    """A file :func:`write_json` wrote, null read back as NaN (but under the keys of ``none_fields``).

    Read as :func:`parse_json` reads (bounded), from a regular file (:func:`open_regular`). Raises OSError
    (FileNotFoundError: no file) or :class:`StaleFile` (a ValueError) saying what is wrong."""
    return nan_for_null(_load_json(path), none_fields)


def save_npz(path: str, arrays: dict):
    """np.savez of ``arrays`` to ``path``, written atomically (:func:`atomic_write`)."""
    def write(tmp):
        with open(tmp, "wb") as f:        # a file object: np.savez would append ".npz" to a bare name
            np.savez(f, **arrays)
    atomic_write(path, write)


# ---------------------------------------------------------------------------
# 2. Files read back: each carries its key and a checksum, and is checked on read
# ---------------------------------------------------------------------------
KEY_FIELD, CHECKSUM_FIELD = "key", "checksum"     # the two fields a keyed JSON file adds to its content
NPZ_KEY, NPZ_CHECKSUM = "__key__", "__checksum__"  # ... and the two arrays a keyed .npz adds


class StaleFile(ValueError):
    """A file read back that cannot be used: unreadable, not a regular file, larger than any this program
    writes, written for another key, edited since it was written (its checksum), or of the wrong structure.
    The message says which."""


# What a file read back may hold, checked before it is parsed or loaded: each bound is far above what this
# program writes and far below what exhausts a machine (each of these ended a run in a traceback, issue 38).
MAX_JSON_BYTES = 256 * 2**20   # a JSON file: ours are at most a few MB (results.json, a training log)
MAX_JSON_DEPTH = 64            # nested arrays and objects: ours nest at most 6 (results.json); 10^5 "["
                               # raised RecursionError
MAX_JSON_DIGITS = 100          # digits of a JSON integer: ours (seeds, steps, counts) have at most 20; 5,000
                               # raised ValueError (Python's limit on int() of a string, 4,300 digits)
MAX_NPZ_BYTES = 2**32          # 4 GiB, the arrays of an .npz uncompressed: our checkpoints hold a few MB, an
                               # evaluation of 10^4 episodes (hvac_hrl.MAX_EVAL_SEEDS) ~0.5 GB; an 8 GiB zip
                               # bomb or a header declaring 10^11 elements is refused
MAX_NPZ_MEMBERS = 100_000      # arrays in an .npz: a checkpoint holds a few hundred


def open_regular(path: str):
    """``path`` opened for reading in binary, if it is a regular file: a FIFO, a device or a folder of that
    name raises :class:`StaleFile` at once (it is opened without blocking, so a FIFO with no writer cannot
    hang the run). FileNotFoundError (an OSError) if there is no file."""
    import stat
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a folder" if stat.S_ISDIR(mode)
                    else "not a regular file")
            raise StaleFile(f"{kind}, not a file this program wrote")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_DIGITS:
        raise ValueError(f"an integer of {len(text.lstrip('-')):,} digits (this program writes at most "
                         f"{MAX_JSON_DIGITS})")
    return int(text)


def _json_depth_ok(value) -> bool:
    """Whether ``value`` (parsed JSON) nests at most MAX_JSON_DEPTH arrays and objects (iteratively: a deep
    value must not exhaust the stack here either)."""
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, (dict, list)):
            if depth > MAX_JSON_DEPTH:
                return False
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict) else item))
    return True


def parse_json(text: str):
    """``json.loads(text)``, bounded as a file read back must be: integers of at most MAX_JSON_DIGITS digits,
    at most MAX_JSON_DEPTH levels of nesting. Raises ValueError saying what is wrong (json.JSONDecodeError for
    text that is not JSON); never RecursionError."""
    deep = f"nested deeper than {MAX_JSON_DEPTH} levels (ours nest at most 6)"
    try:
        value = json.loads(text, parse_int=_bounded_int)
    except RecursionError:
        raise ValueError(deep) from None
    if not _json_depth_ok(value):
        raise ValueError(deep)
    return value


def _load_json(path: str):
    """The JSON in file ``path``: a regular file of at most MAX_JSON_BYTES of UTF-8, parsed by
    :func:`parse_json`. OSError if it cannot be read, :class:`StaleFile` if it is not usable."""
    with open_regular(path) as f:
        raw = f.read(MAX_JSON_BYTES + 1)
    if len(raw) > MAX_JSON_BYTES:
        raise StaleFile(f"larger than {MAX_JSON_BYTES // 2**20} MiB, which no JSON of this program is")
    try:
        return parse_json(raw.decode("utf-8"))
    except ValueError as error:            # UnicodeDecodeError and JSONDecodeError are ValueErrors too
        raise StaleFile(f"unreadable ({type(error).__name__}: {error})") from None


def digest(payload) -> str:
    """A short hash of a JSON-able payload (dataclasses, NumPy values and tuples included): a key."""
    return hashlib.sha1(json.dumps(strict_json(payload), sort_keys=True).encode()).hexdigest()[:10]


def json_checksum(content: dict) -> str:
    """SHA-1 of a dict's strict JSON (sorted keys), the checksum field left out."""
    rest = {k: v for k, v in content.items() if k != CHECKSUM_FIELD}
    return hashlib.sha1(json.dumps(strict_json(rest), sort_keys=True, allow_nan=False).encode()).hexdigest()


def array_checksum(arrays: dict) -> str:
    """SHA-1 over every array's name, dtype, shape and bytes, in name order (the checksum array left out)."""
    h = hashlib.sha1()
    for name in sorted(k for k in arrays if k != NPZ_CHECKSUM):
        a = np.ascontiguousarray(np.asarray(arrays[name]))
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes() if a.dtype.kind != "U" else str(a).encode())
    return h.hexdigest()


def write_keyed_json(path: str, key: str, content: dict, indent: int | None = 1):
    """``content`` (a dict) with its ``key`` and checksum fields, as strict JSON, atomically."""
    body = dict(strict_json(content), **{KEY_FIELD: key})
    body[CHECKSUM_FIELD] = json_checksum(body)
    write_text(path, json.dumps(body, indent=indent, allow_nan=False) + "\n")


def read_keyed_json(path: str, key: str, check=None, none_fields=()) -> dict:
    """The content :func:`write_keyed_json` wrote under ``key`` (its two fields removed, null as NaN but
    under ``none_fields``), after ``check(content)`` (which raises ValueError, KeyError, TypeError or
    IndexError on a wrong structure). Raises :class:`StaleFile` saying what is wrong."""
    try:
        body = _load_json(path)
    except OSError as error:
        raise StaleFile(f"unreadable ({type(error).__name__}: {error})") from None
    if not isinstance(body, dict):
        raise StaleFile(f"not a keyed file of this program (a JSON {type(body).__name__})")
    if body.get(KEY_FIELD) != key:
        raise StaleFile(f"written for another key ({body.get(KEY_FIELD)!r}, this run's is {key!r})")
    if body.get(CHECKSUM_FIELD) != json_checksum(body):
        raise StaleFile("its content does not match its checksum (edited or damaged)")
    content = nan_for_null({k: v for k, v in body.items() if k not in (KEY_FIELD, CHECKSUM_FIELD)},
                           none_fields)
    _check_structure(check, content)
    return content


def save_keyed_npz(path: str, key: str, arrays: dict):
    """``arrays`` with their key and checksum arrays, as an .npz, atomically."""
    arrays = dict(arrays, **{NPZ_KEY: np.array(key)})
    arrays[NPZ_CHECKSUM] = np.array(array_checksum(arrays))
    save_npz(path, arrays)


def load_keyed_npz(path: str, key: str, check=None) -> dict:
    """The arrays :func:`save_keyed_npz` wrote under ``key`` (its two arrays removed), after
    ``check(arrays)``. Raises :class:`StaleFile` saying what is wrong."""
    return check_keyed_arrays(read_npz(path), key, check)


NPY_MAGIC = b"\x93NUMPY"      # the first bytes of a .npy file (NumPy's format)


def read_npz(path: str, max_bytes: int = MAX_NPZ_BYTES) -> dict:
    """Every array of an .npz (no pickles), or :class:`StaleFile` saying why it cannot be read: the one reader
    of every .npz the program reads back (checkpoints, evaluations, studies).

    Checked before any array is loaded (:func:`check_npz_members`): a regular file (:func:`open_regular`: a
    FIFO of the name cannot hang the run), a zip of at most :data:`MAX_NPZ_MEMBERS` arrays whose sizes
    uncompressed add up to at most ``max_bytes`` (a zip bomb is refused unopened), each array's header
    declaring exactly the bytes its member holds (a header claiming 10^11 elements is refused before NumPy
    allocates them), and no Python objects. ``max_bytes``: bytes, default :data:`MAX_NPZ_BYTES` (8 GiB).
    """
    import zipfile
    import zlib
    try:
        with open_regular(path) as f:
            if f.read(len(NPY_MAGIC)) == NPY_MAGIC:
                raise StaleFile("a single .npy array, not an .npz of this program")
            f.seek(0)
            with zipfile.ZipFile(f) as archive:
                check_npz_members(archive, max_bytes)
            f.seek(0)
            with np.load(f, allow_pickle=False) as data:
                return {name: data[name] for name in data.files}
    except StaleFile:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, AttributeError) as error:
        raise StaleFile(f"not a readable .npz (truncated, or another kind of file: {type(error).__name__}: "
                        f"{error})") from None


def check_npz_members(archive, max_bytes: int = MAX_NPZ_BYTES) -> None:
    """:class:`StaleFile` unless the open ``zipfile.ZipFile`` ``archive`` is an .npz of a size this program
    reads: at most MAX_NPZ_MEMBERS members, at most ``max_bytes`` uncompressed in all (the sizes the zip
    declares, which bound what zipfile will inflate), each member a .npy array without Python objects whose
    header's shape x item size is exactly the bytes the member holds. Reads only the headers."""
    import numpy.lib.format as npy
    members = archive.infolist()
    if len(members) > MAX_NPZ_MEMBERS:
        raise StaleFile(f"an .npz of {len(members):,} arrays (this program writes at most a few hundred)")
    total = sum(member.file_size for member in members)
    if total > max_bytes:
        raise StaleFile(f"its arrays would take {total:,} bytes uncompressed, more than the {max_bytes:,} "
                        f"this program reads back (a zip bomb, or not a file of this program)")
    for member in members:
        with archive.open(member) as f:
            version = npy.read_magic(f)
            read_header = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
            shape, _, dtype = read_header(f)
            declared = math.prod(shape) * dtype.itemsize
            if dtype.hasobject:
                raise StaleFile(f"array {member.filename!r} holds Python objects (pickles), which this "
                                "program never writes")
            if declared != member.file_size - f.tell():
                raise StaleFile(f"array {member.filename!r} declares shape {shape} of {dtype} "
                                f"({declared:,} bytes) but holds {member.file_size - f.tell():,} bytes")


def check_keyed_arrays(arrays: dict, key: str | None, check=None) -> dict:
    """``arrays`` as :func:`save_keyed_npz` wrote them, checked: saved under ``key`` (None: any key), matching
    their checksum, and passing ``check(arrays)``; returned without the two added arrays."""
    stored = str(arrays.get(NPZ_KEY, ""))
    if key is not None and stored != key:
        raise StaleFile(f"written for another key ({stored or 'none'!r}, this run's is {key!r})")
    if str(arrays.get(NPZ_CHECKSUM, "")) != array_checksum(arrays):
        raise StaleFile("its arrays do not match their checksum (edited or damaged)")
    arrays = {k: v for k, v in arrays.items() if k not in (NPZ_KEY, NPZ_CHECKSUM)}
    _check_structure(check, arrays)
    return arrays


def _check_structure(check, content):
    if check is None:
        return
    try:
        check(content)
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as error:
        raise StaleFile(f"of the wrong structure ({type(error).__name__}: {error})") from None


# ---------------------------------------------------------------------------
# 3. Output folders: never write into a folder of someone else's files
# ---------------------------------------------------------------------------
MARKER = ".hvac-hrl"     # a file this program leaves in every folder it writes: "an earlier run of ours"


def _entries(path: str, ours) -> tuple:
    """(the entries of folder ``path`` this program did not write, those of them named like ``ours``:
    glob-style patterns of what the program writes there, which a write would replace). Written by it: the
    marker, its temporaries, and folders named like ``ours`` that hold a marker (a copied checkpoints/)."""
    import fnmatch

    def named_ours(name):
        return any(fnmatch.fnmatch(name, pattern) for pattern in ours)
    names = sorted(name for name in os.listdir(path) if name != MARKER and not TMP_PATTERN.match(name)
                   and not (named_ours(name) and os.path.isfile(os.path.join(path, name, MARKER))))
    return names, [name for name in names if named_ours(name)]


def _folders_named_like_files(path: str, ours) -> list:
    """The folders in ``path`` named like one of the files of ``ours`` (the patterns with a suffix, such as
    "*.npz"; "checkpoints" names a folder): a write of that name would fail after the work is done."""
    import fnmatch
    if not os.path.isdir(path):
        return []
    patterns = [pattern for pattern in ours if "." in pattern]
    return sorted(name for name in os.listdir(path) if os.path.isdir(os.path.join(path, name))
                  and any(fnmatch.fnmatch(name, pattern) for pattern in patterns))


def _shown(names: list) -> str:
    return ", ".join(repr(name) for name in names[:3]) + (", ..." if len(names) > 3 else "")


def out_folder_problem(path: str, flag: str = "--out", ours=(), force: bool = False) -> str | None:
    """None if ``path`` is (or can be made) a folder this process may write its files into, else why not.

    Refused: a broken symbolic link, a file, a folder that cannot be written, one holding a folder named like
    a file it writes (a checkpoint's name: the save would fail after the training), and (unless ``force``) a
    folder without :data:`MARKER` that holds anything: without the marker nothing in it was written by
    this program, even a file named like ``ours`` (a user's own RESULTS.md, say), so the message names
    those that a write would replace. A folder that passes gets the marker.
    """
    if os.path.islink(path) and not os.path.exists(path):
        return f"{flag} {path!r} is a broken symbolic link (to {os.readlink(path)!r})"
    if os.path.exists(path) and not os.path.isdir(path):
        return f"{flag} {path!r} is a file, not a folder"
    in_the_way = _folders_named_like_files(path, ours)
    if in_the_way:           # refused even with force: no write can replace a folder
        return (f"{flag} {path!r} holds a folder where this program writes a file ({_shown(in_the_way)}); "
                "move or rename it and run again")
    try:
        if os.path.isdir(path) and not force and not os.path.exists(os.path.join(path, MARKER)):
            foreign, replaced = _entries(path, ours)
            if foreign:
                would = (f": it would write over {_shown(replaced)}" if replaced
                         else "; files of the names this program writes would be replaced")
                return (f"{flag} {path!r} holds files this program did not write ({_shown(foreign)}) and no "
                        f"marker of an earlier run of it ({MARKER!r}); choose a new or empty folder, or add "
                        f"--force to write into it anyway{would}")
        os.makedirs(path, exist_ok=True)
        marker = os.path.join(path, MARKER)
        if not os.path.exists(marker):
            write_text(marker, "A folder hvac-hrl writes its results into (reproduce.py, hvac_hrl.py).\n")
    except OSError as error:
        return f"{flag} {path!r} is not a writable folder: {error.strerror or error}"
    return None


# ---------------------------------------------------------------------------
# 4. Closed pipes: `python reproduce.py | head -1` finishes its work and ends quietly
# ---------------------------------------------------------------------------
SIGPIPE_STATUS = 128 + 13     # what a shell reports for a program stopped by SIGPIPE (signal 13)


class _GuardedStream:
    """A text stream that, once it cannot be written (its reader has gone: BrokenPipeError; a full device:
    ``> /dev/full``; any other OSError), drops what is written to it.

    ``on_close="continue"``: the program goes on (its results are files, not its output) and
    :func:`exit_status` reports the lost stream at the end; ``"exit"``: it ends at once (the output was
    the result), with :data:`SIGPIPE_STATUS` for a closed pipe, else status 1 and one line on stderr.
    """

    def __init__(self, stream, on_close: str, name: str):
        self.stream, self.on_close, self.name, self.lost, self.error = stream, on_close, name, False, None

    def _gone(self, error: OSError):
        self.lost, self.error = True, error
        try:     # point the file descriptor at devnull, so that the interpreter's last flush cannot fail
            os.dup2(os.open(os.devnull, os.O_WRONLY), self.stream.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        if self.on_close == "exit":
            if isinstance(error, BrokenPipeError):
                os._exit(SIGPIPE_STATUS)
            try:
                os.write(2, (stream_failure() + "; what was printed before it is all there is\n").encode())
            except OSError:
                pass
            os._exit(1)

    def write(self, text):
        if not self.lost:
            try:
                return self.stream.write(text)
            except OSError as error:
                self._gone(error)
        return len(text)

    def flush(self):
        if not self.lost:
            try:
                self.stream.flush()
            except OSError as error:
                self._gone(error)

    def __getattr__(self, name):
        return getattr(self.stream, name)


def guard_streams(on_close: str = "continue"):
    """Wrap sys.stdout and sys.stderr so that a reader that stops early (``| head -1``) or a device that
    cannot take the output (``> /dev/full``) costs nothing: with ``"continue"`` the program finishes its work
    and writes its files, with ``"exit"`` it stops at once; either way without a traceback. A stream closed
    before the program started (``>&-``, which leaves it None) writes to the null device; a terminal that
    cannot show a character (``PYTHONIOENCODING=ascii``, a '§' in --help) gets it escaped (``\\xa7``).
    Call :func:`exit_status` at the end."""
    if on_close not in ("continue", "exit"):
        raise ValueError(f"on_close must be 'continue' or 'exit', got {on_close!r}")
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is None:        # started with the stream closed (`>&-`): what it prints goes nowhere
            stream = open(os.devnull, "w", encoding="utf-8")
        if getattr(stream, "errors", None) == "strict" and hasattr(stream, "reconfigure"):
            try:
                stream.reconfigure(errors="backslashreplace")
            except (ValueError, OSError, AttributeError):
                pass
        if not isinstance(stream, _GuardedStream):
            setattr(sys, name, _GuardedStream(stream, on_close, name))


def stream_failure() -> str | None:
    """One line saying which guarded stream could not be written and why (a closed pipe is not a failure:
    its reader chose to stop), or None."""
    for stream in (sys.stdout, sys.stderr):
        if (isinstance(stream, _GuardedStream) and stream.lost
                and not isinstance(stream.error, BrokenPipeError)):
            return f"error: cannot write to {stream.name} ({stream.error.strerror or stream.error})"
    return None


def exit_status(status: int = 0) -> int:
    """``status``, or 1 if a guarded stream could not be written, or :data:`SIGPIPE_STATUS` if one lost its
    reader."""
    if status != 0:
        return status
    if stream_failure() is not None:
        return 1
    lost = any(isinstance(s, _GuardedStream) and s.lost for s in (sys.stdout, sys.stderr))
    return SIGPIPE_STATUS if lost else status


# ---------------------------------------------------------------------------
# 5. Stops: Ctrl-C, SIGTERM and SIGHUP stop a run's processes together, and nothing saved is lost
# ---------------------------------------------------------------------------
class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, a batch system's stop) or SIGHUP (the terminal closed) handled as Ctrl-C is: the
    training pool's workers stop with the run, where the default action left them training on, orphaned.
    ``status`` is the exit status a shell reports for a program ended by that signal (128 + its number:
    143 for SIGTERM, 129 for SIGHUP)."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.status = 128 + int(signum)


def raise_terminated(signum, frame):
    raise Terminated(signum)


# The signals that stop a run as Ctrl-C does (SIGHUP: POSIX only), held while the run's processes are spawned
STOP_SIGNALS = (signal.SIGTERM,) + ((signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ())
HELD_SIGNALS = (signal.SIGINT,) + STOP_SIGNALS
PR_SET_PDEATHSIG = 1          # prctl(2) option (linux/prctl.h): the signal sent when the parent dies
PARENT_POLL_S = 1.0           # s: how often a child without prctl checks that its parent is still there


def ignore_sigint():
    """A manager or worker process leaves Ctrl-C to the main process, which stops everything and prints one
    line; SIGTERM and SIGHUP, held while it was spawned, reach it again (``pool.terminate()`` stops it with
    SIGTERM)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))


def end_with_parent(parent_pid: int):
    """Make this child process end when its parent (process ``parent_pid``) does, however the parent ends
    (SIGKILL included, which no handler of the parent sees): a pool's manager and workers left behind
    otherwise wait for work, orphaned, for ever.

    On Linux the kernel sends SIGKILL at the parent's death (prctl PR_SET_PDEATHSIG, through ctypes);
    elsewhere a daemon thread checks every :data:`PARENT_POLL_S` s that the parent is still this one's.
    Either way, a parent gone before this call (the child was still starting) ends the child at once.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        def watch():
            while os.getppid() == parent_pid:
                time.sleep(PARENT_POLL_S)
            os._exit(1)
        threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


def init_child(parent_pid: int):
    """The initializer of every process a run spawns (manager, workers): :func:`ignore_sigint`, then
    :func:`end_with_parent`."""
    ignore_sigint()
    end_with_parent(parent_pid)


class signals_held:
    """Hold Ctrl-C, SIGTERM and SIGHUP while child processes are spawned; one received meanwhile is raised
    when they are all up.

    A terminal's Ctrl-C goes to the whole process group. A child still importing its modules (before its
    initializer ignores SIGINT) would die with a KeyboardInterrupt traceback, and a parent interrupted halfway
    through spawning leaves a child without its start-up data, or a pool half built. So while spawning, this
    thread blocks these signals (a blocked signal stays blocked across fork and exec: the children are born
    deaf to them; they never need SIGINT, the main process stops them, and their initializer unblocks
    SIGTERM and SIGHUP), and a Python handler only notes one that another thread (OpenBLAS's) received. On
    exit the old handlers are back, and a noted signal is raised: SIGTERM or SIGHUP as :class:`Terminated`,
    Ctrl-C as KeyboardInterrupt.
    """

    def __enter__(self):
        self.noted = set()
        self.active = threading.current_thread() is threading.main_thread()   # signals are the main thread's
        if self.active:
            self.previous = {signum: signal.signal(signum, self._note) for signum in HELD_SIGNALS}
            if hasattr(signal, "pthread_sigmask"):            # POSIX
                signal.pthread_sigmask(signal.SIG_BLOCK, set(HELD_SIGNALS))

    def _note(self, signum, frame):
        self.noted.add(signum)

    def __exit__(self, *exc):
        if not self.active:
            return
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, set(HELD_SIGNALS))   # a pending signal is noted now
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)
        for signum in STOP_SIGNALS:
            if exc[0] is None and signum in self.noted:
                raise Terminated(signum)
        if exc[0] is None and signal.SIGINT in self.noted:
            raise KeyboardInterrupt


# ---------------------------------------------------------------------------
# 6. Code hashes: a result is named after the code that made it
# ---------------------------------------------------------------------------
def _without_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return tree


def _without_calls(tree: ast.Module, names) -> ast.Module:
    """The module without its top-level statements that only call one of ``names`` (``register(...)``)."""
    def is_skipped(node):
        return (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
                and isinstance(node.value.func, ast.Name) and node.value.func.id in names)
    tree.body = [node for node in tree.body if not is_skipped(node)] or [ast.Pass()]
    return tree


def code_hash(files, folder: str | None = None, skip_calls=()) -> str:
    """A hash of the code of source files (by default the ones next to this file), so that a result named
    by it is recomputed when the code changes. Comments, docstrings and layout are left out (the hash is
    of each file's syntax tree without docstrings), so editing them recomputes nothing; the syntax tree's
    form can differ between Python versions, so a new Python may recompute what an old one saved.

    ``skip_calls``: names of functions whose top-level calls are left out too (hvac_hrl's ``register``:
    what of an agent's entry shapes a training is in every training key, so a new or changed agent
    retrains that agent, not every other)."""
    folder = folder or os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha1()
    for name in files:
        with open(os.path.join(folder, name), "rb") as f:
            tree = _without_calls(_without_docstrings(ast.parse(f.read(), filename=name)), skip_calls)
        h.update(name.encode() + b"\0" + ast.dump(tree, include_attributes=False).encode())
    return h.hexdigest()[:10]


def code_hash_of_text(source: str) -> str:
    """:func:`code_hash` of source text (a function's, say), docstrings left out: dedented and parsed."""
    import textwrap
    tree = _without_docstrings(ast.parse(textwrap.dedent(source)))
    return hashlib.sha1(ast.dump(tree, include_attributes=False).encode()).hexdigest()[:10]
