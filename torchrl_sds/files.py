"""Files written whole or not at all, by one writer, and read back without running code."""

from __future__ import annotations

import contextlib
import fcntl
import glob
import hashlib
import io
import json
import os
import pickle
import re
import shutil
import stat
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO, TextIO

import torch
from tensordict import TensorDict

__all__ = [
    "MANIFEST",
    "load_checkpoint",
    "load_memmap_safely",
    "manifest_digest",
    "refuse_unless_plain_file",
    "save_atomically",
    "save_figure_atomically",
    "sole_writer",
    "verify_manifest",
    "write_bytes_atomically",
    "write_manifest",
    "write_text_atomically",
]

#: The file, in a saved folder, that lists its other files' sizes and SHA-256 digests.
MANIFEST = "manifest.json"


def current_umask() -> int:
    """This process's umask, read without changing it where Linux tells it (``os.umask`` sets it,
    and a thread creating a file meanwhile would get the wrong mode)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: A side file's (or folder's) name: ``.<target name>.<writer's pid>.<mkstemp's random part>.partial``,
#: and ``-replaced`` after it for the folder a folder's writer moves aside.
_SIDE_FILE = r"\.{name}\.(\d+)\.[A-Za-z0-9_]{{8}}\.partial(-replaced)?"
#: How old a dead writer's side file must be before a write removes it.
_LEFTOVER_SECONDS = 60.0


def refuse_unless_plain_file(path: str | Path) -> Path:
    """``path`` if nothing is there or a plain file is; else ``FileExistsError`` naming it.

    A symbolic link, a folder, a FIFO or a device where a run writes its files is refused: a
    write would follow it out of the run folder, or block, or replace it unseen.
    """
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    if not stat.S_ISREG(mode):
        kind = "a symbolic link" if stat.S_ISLNK(mode) else "a folder" if stat.S_ISDIR(mode) else "not a plain file"
        raise FileExistsError(f"{str(path)!r} is {kind}; refusing to write through it (remove it to write there).")
    return path


def _replace_atomically(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
    """``write`` into a side file of this writer alone, made durable (fsync), then renamed over
    ``path`` (atomic; the folder is synced after, so the rename is durable too): a reader sees
    the old file or the new one, and two writers never share a side file. A file that is
    rewritten keeps its mode; a new one gets the umask's. The side files that killed writers
    left beside ``path`` go with the next write."""
    path = refuse_unless_plain_file(path)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~current_umask()
    descriptor, partial = tempfile.mkstemp(dir=path.parent, prefix=side_name(path), suffix=".partial")
    try:
        with os.fdopen(descriptor, "wb") as file:
            write(file)
            file.flush()
            os.fchmod(file.fileno(), mode)  # mkstemp's are private (0600)
            os.fsync(file.fileno())
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(partial)
        raise
    _sync_folder(path.parent)
    remove_dead_writers_leftovers(path)


def side_name(path: Path) -> str:
    """The prefix of this process's side files (or folders) for ``path``."""
    return f".{path.name}.{os.getpid()}."


def remove_dead_writers_leftovers(path: Path) -> None:
    """Removes the side files and folders beside ``path`` of writers that are gone (killed
    mid-write), once they are a minute old; a live writer's are left alone."""
    side_file = re.compile(_SIDE_FILE.format(name=re.escape(path.name)))
    for leftover in path.parent.glob(f".{glob.escape(path.name)}.*.partial*"):
        writer = side_file.fullmatch(leftover.name)
        with contextlib.suppress(FileNotFoundError):  # another writer may remove it first
            old = time.time() - leftover.lstat().st_mtime > _LEFTOVER_SECONDS
            if writer and old and not _running(int(writer.group(1))):
                shutil.rmtree(leftover) if leftover.is_dir() and not leftover.is_symlink() else leftover.unlink()


def _sync_folder(folder: Path) -> None:
    """fsync ``folder``, making a rename in it durable (where the platform allows it)."""
    with contextlib.suppress(OSError):
        descriptor = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)


def _running(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def save_atomically(path: str | Path, state) -> None:
    """``torch.save(state, path)`` through a side file renamed over ``path``.

    A write killed half-way never replaces the last good file (the rename is atomic; fsync
    makes the new file durable before it).

    Examples:
        >>> import tempfile, torch
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> save_atomically(path, {"step": 3})
        >>> torch.load(path, weights_only=True)["step"]
        3
    """
    _replace_atomically(path, lambda file: torch.save(state, file))


def write_bytes_atomically(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` as :func:`save_atomically` saves: whole or not at all.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "plot.png"
        >>> write_bytes_atomically(path, b"PNG")
        >>> path.read_bytes()
        b'PNG'
    """
    _replace_atomically(path, lambda file: file.write(data))


def write_text_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` as :func:`save_atomically` saves: whole or not at all.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "summary.json"
        >>> write_text_atomically(path, '{"success": 0.5}')
        >>> path.read_text()
        '{"success": 0.5}'
    """
    write_bytes_atomically(path, text.encode())


def save_figure_atomically(figure, path: str | Path, **savefig_kwargs) -> None:
    """``figure.savefig(path)`` (a matplotlib figure) written as :func:`save_atomically` saves."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format=Path(path).suffix.lstrip(".") or None, **savefig_kwargs)
    write_bytes_atomically(path, buffer.getvalue())


@contextlib.contextmanager
def sole_writer(folder: str | Path) -> Iterator[None]:
    """Makes this process the only one writing into ``folder`` for the ``with`` block.

    A second process asking for the same folder (a worker left running by a killed multirun,
    the same command started twice) gets a ``RuntimeError`` naming the folder and the process
    that holds it, before it writes anything. The lock is the kernel's (``flock`` on
    ``folder/.writer.lock``): it goes with its process, however that ends.

    Examples:
        >>> import tempfile
        >>> folder = tempfile.mkdtemp()
        >>> with sole_writer(folder):
        ...     pass
        >>> with sole_writer(folder):  # free again once the block is left
        ...     pass
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = folder.resolve()
    if key in _HELD_FOLDERS:
        raise RuntimeError(f"this process writes into {str(folder)!r} already (a sole_writer within another).")
    lock_path = refuse_unless_plain_file(folder / ".writer.lock")
    with open(lock_path, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "unknown"
            raise RuntimeError(
                f"another process (pid {holder}) is writing into {str(folder)!r}; wait for it to end or stop it, "
                "then run again (a run folder has one writer at a time)."
            ) from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        _HELD_FOLDERS[key] = lock
        try:
            yield
        finally:
            _HELD_FOLDERS.pop(key, None)
            if not lock.closed:  # a forked child closed its copy (_release_in_child)
                fcntl.flock(lock, fcntl.LOCK_UN)


#: The lock files of the folders this process holds (:func:`sole_writer`).
_HELD_FOLDERS: dict[Path, TextIO] = {}


def _release_in_child() -> None:
    """A forked child closes its copies of the parent's locks, so they go with the parent."""
    for lock in _HELD_FOLDERS.values():
        lock.close()
    _HELD_FOLDERS.clear()


os.register_at_fork(after_in_child=_release_in_child)


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def _saved_files(folder: Path) -> list[Path]:
    """Every entry of ``folder`` that is not a folder (links and FIFOs included), its manifest aside."""
    return sorted(p for p in folder.rglob("*") if not (p.is_dir() and not p.is_symlink()) and p != folder / MANIFEST)


def _manifest_text(folder: Path) -> str:
    files = _saved_files(folder)
    for path in files:  # a link would digest a file elsewhere, a FIFO block the digest forever
        if path.is_symlink() or not path.is_file():
            raise ValueError(f"{str(path)!r} is not a plain file: a saved folder holds plain files only.")
    manifest = {str(p.relative_to(folder)): {"bytes": p.stat().st_size, "sha256": _digest(p)} for p in files}
    return json.dumps(manifest, indent=1)


def write_manifest(folder: str | Path) -> None:
    """Lists every file of ``folder`` with its size and SHA-256 digest in ``folder/manifest.json``."""
    write_text_atomically(Path(folder) / MANIFEST, _manifest_text(Path(folder)))


def verify_manifest(folder: str | Path, remedy: str) -> bool:
    """Raises ``ValueError``, naming the file and ``remedy``, if a file of ``folder`` is missing,
    truncated or changed since :func:`write_manifest`, if the folder holds a file the manifest
    does not list, or if the manifest is not one (not a plain file of the folder, or not a table
    of sizes and digests). Returns False if there is no manifest."""
    folder = Path(folder)
    manifest_path = folder / MANIFEST
    if not os.path.lexists(manifest_path):
        return False
    try:
        manifest = json.loads(read_small_file(folder, manifest_path))
        entries = {name: (entry["bytes"], entry["sha256"]) for name, entry in manifest.items()}
        if not all(type(size) is int and isinstance(sha256, str) for size, sha256 in entries.values()):
            raise ValueError("an entry whose bytes are not a whole number or whose sha256 is not a string")
    except (ValueError, UnicodeDecodeError, AttributeError, KeyError, TypeError) as error:
        raise ValueError(f"{str(manifest_path)!r} is not a manifest ({error}); {remedy}") from error
    listed = {folder / name for name in entries}
    unlisted = [str(p.relative_to(folder)) for p in _saved_files(folder) if p not in listed]
    if unlisted:
        raise ValueError(f"{str(folder)!r} holds files its manifest does not list: {unlisted[:5]}; {remedy}")
    for name, (size, sha256) in entries.items():
        path = folder / name
        if "\0" in name or not _inside(folder, path):
            raise ValueError(f"{str(manifest_path)!r} names {name!r}, a file outside the folder; {remedy}")
        if path.is_symlink() or not path.is_file():
            raise ValueError(f"{str(path)!r} is missing from the saved folder {str(folder)!r}; {remedy}")
        if path.stat().st_size != size or _digest(path) != sha256:
            change = (
                f"{path.stat().st_size} bytes where {size} were saved"
                if path.stat().st_size != size
                else "its bytes changed since it was saved"
            )
            raise ValueError(f"{str(path)!r} is truncated or corrupt ({change}); {remedy}")
    return True


def manifest_digest(folder: str | Path) -> str:
    """The SHA-256 of ``folder``'s manifest: one digest of every file's contents, which names
    the data a run learned from (its id only names how it was made). A folder saved before
    manifests existed gets the digest its manifest would have.

    Examples:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "data.bin").write_bytes(b"play")
        >>> before = manifest_digest(folder)
        >>> write_manifest(folder)
        >>> manifest_digest(folder) == before
        True
    """
    folder = Path(folder)
    manifest = folder / MANIFEST
    text = read_small_file(folder, manifest) if os.path.lexists(manifest) else _manifest_text(folder).encode()
    return hashlib.sha256(text).hexdigest()


def _inside(folder: Path, path: Path) -> bool:
    """Whether ``path`` lies in ``folder`` once ``..`` and symbolic links are resolved."""
    return path.resolve().is_relative_to(folder.resolve())


def load_checkpoint(
    path: str | Path, *, required: tuple[str, ...] = (), map_location=None, kind: str = "checkpoint"
) -> dict:
    """A file written by :func:`save_atomically` (a checkpoint, or another ``kind`` of saved
    state), or a ``RuntimeError`` that names the file and the remedy when it is empty,
    truncated, corrupt, lacks one of the ``required`` entries, or holds anything but tensors and
    plain containers (such a file needs pickle, which can run code: it is refused unread, see
    docs/reliability.md)."""
    path = Path(path)
    remedy = f"delete {str(path)!r} to start over (or restore it from a copy)"
    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except pickle.UnpicklingError as error:
        # weights_only's unpickler names the global it refused to import; garbage has none
        needed = re.search(r"GLOBAL (\S+)", str(error))
        if needed is None:
            raise RuntimeError(f"{str(path)!r} is not a readable {kind} (UnpicklingError); {remedy}.") from error
        raise RuntimeError(
            f"{str(path)!r} holds an object only pickle can rebuild ({needed.group(1)}): pickle can run code, "
            f"so the file is refused unread; {remedy}."
        ) from error
    except Exception as error:  # torch.load raises several kinds on damaged files
        raise RuntimeError(
            f"{str(path)!r} is not a readable {kind} ({type(error).__name__}: {str(error)[:200]}); {remedy}."
        ) from error
    missing = [key for key in required if not isinstance(state, dict) or key not in state]
    if missing:
        raise RuntimeError(f"{str(path)!r} is not a {kind} of this code (it lacks {missing}); {remedy}.")
    return state


#: The dtypes a tensor of a saved folder may have, by the name tensordict's ``meta.json`` gives.
_DTYPES = {
    str(dtype): dtype
    for dtype in (
        *(torch.float16, torch.bfloat16, torch.float32, torch.float64, torch.complex64, torch.complex128),
        *(torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64),
    )
}
_TENSORDICT_TYPE = "<class 'tensordict._td.TensorDict'>"
_FOLDER_ENTRIES = {"shape", "device", "_type"}


def load_memmap_safely(path: str | Path, *, memory_map: bool = False) -> TensorDict:
    """A folder written by ``TensorDict.memmap``, read without unpickling or importing anything.

    ``TensorDict.load_memmap`` rebuilds non-tensor entries with pickle, which runs whatever code
    the file names, and imports the module that the metadata names for a tensorclass. This
    reader accepts nested TensorDicts of plain tensors only: every
    ``meta.json`` is parsed as JSON, every tensor is read as raw bytes of the dtype and shape it
    declares, and anything else (a non-tensor entry, its ``.pickle`` file, a file no entry
    names, a link out of the folder, a size that does not match) is refused with a
    ``ValueError`` naming the file. With ``memory_map=True`` the tensors are mapped from their
    files (read as they are used, for data larger than memory; writing to them writes the
    files), else read into memory.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> folder = Path(tempfile.mkdtemp()) / "data"
        >>> data = TensorDict(
        ...     a=torch.arange(3),
        ...     b=TensorDict(c=torch.ones(3, 2), batch_size=[3]),
        ...     batch_size=[3],
        ... )
        >>> _ = data.memmap(folder)
        >>> load_memmap_safely(folder)["b", "c"].shape
        torch.Size([3, 2])
    """
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"No saved TensorDict folder at {str(root)!r}.")
    return _read_folder(root, root, memory_map, allowed_extra={MANIFEST})


#: How deep a saved folder may nest, and how large its metadata files may be.
_MAX_DEPTH, _MAX_METADATA_BYTES = 64, 16 << 20


def read_small_file(root: Path, path: Path, limit: int = _MAX_METADATA_BYTES) -> bytes:
    """The bytes of ``path``, a plain file (not a link, a FIFO or a device) inside ``root``, of at
    most ``limit`` bytes; else ``ValueError`` naming it (a FIFO would block a reader forever)."""
    try:
        mode = os.lstat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        raise ValueError(f"{str(path)!r} is missing from the saved folder {str(root)!r}") from None
    if not stat.S_ISREG(mode) or not _inside(root, path):
        raise ValueError(f"{str(path)!r} is not a plain file of the saved folder {str(root)!r}")
    with open(path, "rb") as file:
        data = file.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{str(path)!r} is larger than {limit} bytes, more than any metadata of a saved folder")
    return data


def _shape(value) -> list[int] | None:
    """``value`` as a shape (a list of sizes a tensor can have), or None."""
    if not isinstance(value, list) or not all(type(n) is int and 0 <= n < 2**62 for n in value):
        return None
    return value


def _read_folder(root: Path, folder: Path, memory_map: bool, allowed_extra=frozenset(), depth: int = 0) -> TensorDict:
    def refuse(path: Path, problem: str) -> ValueError:
        return ValueError(f"{str(path)!r} {problem}; it is refused unread (only folders of plain tensors are loaded).")

    meta_path = folder / "meta.json"
    if depth > _MAX_DEPTH:
        raise refuse(folder, f"nests deeper than {_MAX_DEPTH} folders")
    if folder.is_symlink() or not _inside(root, folder):
        raise refuse(folder, "is a link out of the saved folder")
    try:
        meta = json.loads(read_small_file(root, meta_path))
        batch_size = _shape(meta["shape"])
        device = meta.get("device")
        if batch_size is None or not (device is None or isinstance(device, str)):
            raise ValueError(f"shape {meta['shape']!r}, device {device!r}")
    except (ValueError, UnicodeDecodeError, KeyError, TypeError) as error:  # JSONDecodeError is a ValueError
        raise refuse(meta_path, f"is not a TensorDict folder's metadata ({error})") from error
    if meta.get("_type") != _TENSORDICT_TYPE:
        raise refuse(meta_path, f"describes a {meta.get('_type')!r}, not a plain TensorDict")
    entries, expected = {}, {"meta.json", *allowed_extra}
    for key, entry in meta.items():
        if key in _FOLDER_ENTRIES:
            continue
        if not isinstance(entry, dict) or not key or key.startswith(".") or "/" in key or "\0" in key:
            raise refuse(meta_path, f"has an entry {key!r} that is not a tensor or a TensorDict")
        if entry == {"type": "TensorDict"}:
            entries[key] = _read_folder(root, folder / key, memory_map, depth=depth + 1)
            expected.add(key)
        elif set(entry) == {"device", "shape", "dtype", "is_nested"} and entry["is_nested"] is False:
            entries[key] = _read_tensor(root, folder / f"{key}.memmap", entry, memory_map, refuse)
            expected.add(f"{key}.memmap")
        else:
            raise refuse(meta_path, f"has an entry {key!r} of kind {entry.get('type', entry)!r}, not a plain tensor")
    strays = sorted(p.name for p in folder.iterdir() if p.name not in expected)
    if strays:
        raise refuse(folder / strays[0], f"is not one of the folder's entries (strays: {strays})")
    try:
        return TensorDict(entries, batch_size=batch_size, device=None if device is None else torch.device(device))
    except (RuntimeError, ValueError, AssertionError) as error:  # a batch size or device the entries do not fit
        raise refuse(meta_path, f"does not fit its entries, or names a device not here ({error})") from error


def _read_tensor(root: Path, path: Path, entry: dict, memory_map: bool, refuse) -> torch.Tensor:
    dtype = _DTYPES.get(entry["dtype"]) if isinstance(entry["dtype"], str) else None
    shape = _shape(entry["shape"])
    if dtype is None or shape is None:
        raise refuse(path, f"is declared as dtype {entry['dtype']!r}, shape {entry['shape']!r}, not a tensor's")
    shape = torch.Size(shape)
    if path.is_symlink() or not path.is_file() or not _inside(root, path):
        raise refuse(path, "is missing, or not a plain file of the folder")
    size, expected = path.stat().st_size, shape.numel() * dtype.itemsize
    if size != expected:
        raise refuse(path, f"holds {size} bytes where dtype {dtype} and shape {list(shape)} take {expected}")
    if shape.numel() == 0:
        return torch.empty(shape, dtype=dtype)
    return torch.from_file(str(path), shared=memory_map, size=shape.numel(), dtype=dtype).reshape(shape)
