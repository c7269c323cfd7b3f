"""Where a command writes: only inside its ``--out``, and never over the user's own data.

Every command with an ``--out`` goes through this module:

- :func:`check_out` refuses an ``--out`` that is a file, an input of the command, a folder
  holding an input, a folder inside an input, or a non-empty folder that is not a phenoskel
  result of the same command (``force`` lets it replace another command's result, never a
  folder phenoskel did not write). Nothing is touched when it refuses.
- :func:`result_folder` builds a result as ``.<name>.partial`` beside ``--out`` and swaps it
  in when complete (``vine run``, ``skeletonize``, ``seg predict``, ``demo``, ...).
- :func:`resumable_folder` opens a result folder that a command fills one item at a time and
  continues after a kill (``vine batch``, ``synth vines``, ``seg train``, ``seg eval``).
- :func:`safe_output_name` turns a name read from an input (a frame name) into a file name
  that cannot leave the folder it is joined to.

A phenoskel result is marked by :data:`MANIFEST` (``.phenoskel.json``: the command, the
phenoskel version and what else the command records, e.g. the settings hash of a vine run).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import os
import re
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

from phenoskel import __version__, atomic

MANIFEST = ".phenoskel.json"

Input = str | os.PathLike | None


class OutputError(ValueError):
    """An ``--out`` that phenoskel refuses to write; the message is one line naming it."""


def check_out(out: str | os.PathLike, *, command: str, inputs: Iterable[Input] = (), force: bool = False) -> Path:
    """Check that ``command`` may write its result to ``out``; return ``out`` resolved.

    Parameters
    ----------
    out : path
        The ``--out`` folder. Symbolic links are followed: the checks and the writing apply to
        the folder the link points to.
    command : str
        The command's name as typed, e.g. ``"vine run"``; recorded in the manifest.
    inputs : iterable of path or None
        Files and folders the command reads (``None`` entries are skipped).
    force : bool
        Also replace a phenoskel result written by another command.

    Returns
    -------
    Path
        ``out`` made absolute with symbolic links resolved.

    Raises
    ------
    OutputError
        ``out`` is the file system root, a file, an input, holds an input, lies inside an
        input, or is a non-empty folder that is not a phenoskel result of ``command`` (of any
        command, with ``force``).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> scan = pathlib.Path(tempfile.mkdtemp())
    >>> check_out(scan.parent / "result", command="vine run", inputs=[scan]).name
    'result'
    >>> try:
    ...     check_out(scan / "result", command="vine run", inputs=[scan])
    ... except OutputError as exc:
    ...     print("lies inside the input" in str(exc))
    True
    """
    given = Path(out)
    out = given.expanduser().resolve()
    if out.parent == out:
        raise OutputError(f"--out {given} is the file system root; name a folder for the results")
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {given} is a file, not a folder; name a folder for the results")
    _refuse_inputs(out, given, inputs, option="--out", noun="folder")
    if out.is_dir() and any(out.iterdir()):
        manifest = read_manifest(out)
        if manifest is None:
            raise OutputError(f"--out {given} is a folder phenoskel did not write (no {MANIFEST}) and is not empty; "
                              "name a new or empty folder")
        if manifest.get("command") != command and not force:
            raise OutputError(f"--out {given} holds the result of 'phenoskel {manifest.get('command')}'; "
                              "name another folder, or pass --force to replace it")
    return out


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The manifest of a phenoskel result folder, or None when ``folder`` has none (or an unreadable one)."""
    path = Path(folder) / MANIFEST
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) and isinstance(value.get("command"), str) else None


def write_manifest(folder: str | os.PathLike, command: str, **extra) -> Path:
    """Mark ``folder`` as the result of ``command`` (atomically); ``extra`` is recorded beside it."""
    return atomic.write_json(Path(folder) / MANIFEST, {"command": command, "phenoskel": __version__, **extra})


@contextlib.contextmanager
def result_folder(out: str | os.PathLike, *, command: str, inputs: Iterable[Input] = (), force: bool = False,
                  manifest: dict | None = None) -> Iterator[Path]:
    """Yield an empty folder to build the result in; it replaces ``out`` when the block succeeds.

    The folder is ``.<name>.partial`` beside ``out``, marked with the manifest from the start.
    When the block raises, it is removed and ``out`` is left as it was. On Linux the finished
    folder and the old ``out`` are exchanged in one rename (``renameat2``), so ``out`` always
    holds a complete result; elsewhere the old result is first moved to ``.<name>.old``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "result"
    >>> with result_folder(out, command="demo") as folder:
    ...     _ = (folder / "a.txt").write_text("done")
    >>> sorted(p.name for p in out.iterdir())
    ['.phenoskel.json', 'a.txt']
    """
    inputs = tuple(inputs)  # checked twice
    out = check_out(out, command=command, inputs=inputs, force=force)
    partial = out.with_name(f".{out.name}.partial")
    _remove_leftover(partial)
    partial.mkdir(parents=True)
    try:
        write_manifest(partial, command, **(manifest or {}))
        yield partial
        check_out(out, command=command, inputs=inputs, force=force)  # the block may have run long
        swap_in(partial, out)
    finally:
        shutil.rmtree(partial, ignore_errors=True)


def resumable_folder(out: str | os.PathLike, *, command: str, inputs: Iterable[Input] = (), force: bool = False,
                     manifest: dict | None = None) -> Path:
    """Open ``out`` for a command that fills it item by item and resumes after a kill.

    ``out`` is created (and marked) when missing or empty, kept as it is when it is a result
    of ``command``, and emptied first when it is another command's result and ``force`` is
    given. The command writes each item atomically inside it. Returns ``out`` resolved.
    """
    out = check_out(out, command=command, inputs=inputs, force=force)
    existing = read_manifest(out) if out.is_dir() else None
    if existing is not None and existing.get("command") == command:
        return out
    if existing is not None:  # another command's result, and force was given
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, command, **(manifest or {}))
    return out


def settings_hash(settings: dict) -> str:
    """Short SHA-256 of a command's settings (key order does not matter): what a result's
    manifest records as ``settings_hash`` and a batch compares to resume.

    Examples
    --------
    >>> settings_hash({"a": 1, "b": [2, 3]}) == settings_hash({"b": [2, 3], "a": 1})
    True
    """
    import hashlib

    text = json.dumps(settings, sort_keys=True, default=_json_value)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _json_value(value):
    """numpy scalars and arrays, paths: as JSON reads them back."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def check_out_file(path: str | os.PathLike, *, inputs: Iterable[Input] = (), option: str = "--out") -> Path:
    """Refuse an output file that is an input, lies inside an input folder or is a folder; return it resolved."""
    given = Path(path)
    path = given.expanduser().resolve()
    if path.is_dir():
        raise OutputError(f"{option} {given} is a folder; name a file")
    _refuse_inputs(path, given, inputs, option=option, noun="file")
    return path


def _refuse_inputs(target: Path, given: Path, inputs: Iterable[Input], *, option: str, noun: str) -> None:
    """Refuse an output ``target`` (resolved; ``given`` as typed) that is, holds or lies inside an input."""
    for item in inputs:
        if item is None:
            continue
        source = Path(item).expanduser().resolve()
        if target == source:
            raise OutputError(f"{option} {given} is the input {item}; name another {noun}"
                              + (" for the results" if noun == "folder" else ""))
        if target in source.parents:
            raise OutputError(f"{option} {given} holds the input {item}; name a {noun} that does not contain it")
        if source in target.parents:
            raise OutputError(f"{option} {given} lies inside the input {item}; name a {noun} outside it")


_UNSAFE = re.compile(r"[\x00-\x1f/\\:]")


def safe_output_name(name: str, *, subfolders: bool = False) -> str:
    """A file name made from ``name`` that stays inside the folder it is joined to.

    Path separators (``/``, ``\\``), ``:`` and control characters become ``_``, and leading
    dots become ``_`` (no ``..``, no hidden files). With ``subfolders``, ``/`` separates
    folders instead: each part is made safe on its own and empty parts are dropped, so an
    absolute name becomes relative. Ordinary names (``side_00``, ``vine_a/side_00``) come
    back unchanged.

    Examples
    --------
    >>> safe_output_name("side_00"), safe_output_name("../../etc/passwd")
    ('side_00', '___.._etc_passwd')
    >>> safe_output_name("/abs/../frame", subfolders=True)
    'abs/__/frame'
    """
    if not isinstance(name, str):
        raise TypeError(f"an output name must be a string, got {type(name).__name__}")
    if subfolders:
        parts = [p for p in re.split(r"[/\\]", name) if p]
        return "/".join(safe_output_name(p) for p in parts) or "_"
    cleaned = _UNSAFE.sub("_", name)
    stripped = cleaned.lstrip(".")
    return ("_" * (len(cleaned) - len(stripped)) + stripped) or "_"


def output_path(folder: str | os.PathLike, name: str, *, suffix: str = "", prefix: str = "",
                subfolders: bool = False) -> Path:
    """``folder / (prefix + safe_output_name(name) + suffix)``, checked to lie inside ``folder``.

    Examples
    --------
    >>> output_path("/r/figures", "../x", prefix="overlay_", suffix=".png").as_posix()
    '/r/figures/overlay____x.png'
    """
    folder = Path(folder)
    relative = safe_output_name(name, subfolders=subfolders)
    head, _, tail = relative.rpartition("/")
    path = folder / head / f"{prefix}{tail}{suffix}" if head else folder / f"{prefix}{tail}{suffix}"
    if os.path.commonpath([os.path.abspath(folder), os.path.abspath(path)]) != os.path.abspath(folder):
        raise OutputError(f"output name {name!r} would leave {folder}")  # unreachable by construction
    return path


def remove_swap_leftovers(out: str | os.PathLike) -> None:
    """Remove the ``.<name>.partial`` / ``.<name>.old`` folders beside the finished result
    ``out`` that a run killed during :func:`result_folder`'s swap left: phenoskel's own, and
    marked before ``out`` was (so they hold the result ``out`` replaced, not the work of a run
    still writing). Anything else there is left alone."""
    out = Path(out)
    finished = out / MANIFEST
    if not finished.is_file():
        return
    for suffix in (".partial", ".old"):
        folder = out.with_name(f".{out.name}{suffix}")
        marked = folder / MANIFEST
        if (folder.is_dir() and not folder.is_symlink() and marked.is_file() and read_manifest(folder) is not None
                and marked.stat().st_mtime_ns < finished.stat().st_mtime_ns):
            shutil.rmtree(folder)


def _remove_leftover(folder: Path) -> None:
    """Remove a ``.partial``/``.old`` folder a killed run left, when it is phenoskel's own."""
    if not folder.exists() and not folder.is_symlink():
        return
    if folder.is_dir() and not folder.is_symlink() and (read_manifest(folder) is not None or _unmarked_leftover(folder)):
        shutil.rmtree(folder)
        return
    raise OutputError(f"{folder} is in the way of the result and phenoskel did not write it; move it away")


def _unmarked_leftover(folder: Path) -> bool:
    """True when ``folder`` is empty or holds only the temporary file of a manifest: a run
    killed between creating its ``.partial`` folder and marking it leaves that."""
    manifest = Path(MANIFEST)
    return all(p.is_file() and not p.is_symlink() and p.name.startswith(f".{manifest.stem}.") and p.name.endswith(manifest.suffix)
               for p in folder.iterdir())


def swap_in(partial: Path, out: Path) -> None:
    """Put the finished folder ``partial`` in place of ``out`` (which may exist).

    On Linux the two are exchanged in one rename, so ``out`` always holds a complete folder
    and ``partial`` is left holding the old one for the caller to remove; elsewhere the old
    ``out`` is moved to ``.<name>.old`` and removed after the rename.
    """
    if not out.exists():
        os.replace(partial, out)
        return
    if _exchange(partial, out):  # partial now holds the old result
        return
    old = out.with_name(f".{out.name}.old")
    _remove_leftover(old)
    os.replace(out, old)
    os.replace(partial, out)
    shutil.rmtree(old, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic rename (Linux ``renameat2``); False where that is not available."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    return False  # e.g. a file system without RENAME_EXCHANGE: fall back to two renames
