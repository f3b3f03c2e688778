"""The writing rule, in one place (docs/safety.md): a command writes a file only where nothing is
there yet or where the file there is of the kind the command itself writes, and into a folder
only if the folder is new, empty, or holds only the files the command writes there.

Each command checks its outputs with these before its first episode, so a refusal costs
nothing; the refusal names the file it would have replaced. Nothing here deletes anything.
"""

from __future__ import annotations

import json
import os
import pathlib

# what a file of each kind starts with: a file already at an output path is replaced only if it
# is of the kind the command writes (a plot replaces a plot, never an agent's model)
SIGNATURES = {
    ".png": (b"\x89PNG\r\n\x1a\n",),
    ".gif": (b"GIF87a", b"GIF89a"),
    ".mp4": None,  # checked by its 'ftyp' box at byte 4
}

# what only a training run's folder holds (cspr_gym.training.runs), and an agent's manifest: a
# folder holding one of them belongs to a run or an agent, whose own commands alone write into it
RUN_MARKERS = ("run.json", "checkpoint", "eval", "tb", "progress.json")
AGENT_MARKER = "agent.json"


def owner_of(folder: pathlib.Path) -> str | None:
    """'a training run' or 'an agent' where folder is one's, else None."""
    if any((folder / m).exists() for m in RUN_MARKERS):
        return "a training run"
    if (folder / AGENT_MARKER).is_file():
        return "an agent"
    return None


def _starts_with(path: pathlib.Path, n: int = 16) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def begins_with(path: pathlib.Path, head: bytes) -> bool:
    """Whether the file at path begins with head (a CSV a command writes begins with its header)."""
    try:
        return _starts_with(path, len(head)) == head
    except OSError:
        return False


def holder_of(path: pathlib.Path, kind: str | None = None) -> pathlib.Path | None:
    """The nearest folder above path (itself excluded) that is a run's or an agent's (of `kind`,
    owner_of's words, where given), or None."""
    return next((f for f in pathlib.Path(path).absolute().parents
                 if f.is_dir() and owner_of(f) and (kind is None or owner_of(f) == kind)), None)


def is_kind(path: pathlib.Path, suffix: str) -> bool:
    """Whether the regular file at path is a file of the kind `suffix` names (by its first bytes)."""
    try:
        head = _starts_with(path)
    except OSError:
        return False
    if suffix == ".mp4":
        return head[4:8] == b"ftyp"
    return any(head.startswith(sig) for sig in SIGNATURES.get(suffix) or ())


def json_with(path: pathlib.Path, keys: tuple, max_bytes: int = 64 << 20) -> bool:
    """Whether the file at path is a JSON object holding every one of `keys` (a command's own report)."""
    try:
        if path.stat().st_size > max_bytes:
            return False
        doc = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and all(k in doc for k in keys)


def check_output_file(path: str | os.PathLike, option: str, own=None, suffixes: tuple | None = None,
                      into_agent: bool = False) -> pathlib.Path:
    """Refuse an output path this command must not write: a folder, a link, a file directly in a
    run's or an agent's folder or below it (into_agent: an agent's own file, written by an agent
    command, as `cspr learning-curve`'s default), or a file already there
    that `own(path)` does not recognise as this command's kind (by default: a file of the
    suffix's kind, SIGNATURES). suffixes: the endings allowed. Returns the path."""
    p = pathlib.Path(path)
    holder = holder_of(p)
    owner = owner_of(holder) if holder is not None else None
    if owner is not None and not (into_agent and owner == "an agent"):
        raise FileExistsError(f"{option} {str(p)!r} lies in {owner}'s folder {str(holder)!r}, which only its own "
                              "commands write into; give a path outside it")
    if p.is_dir() and not p.is_symlink():
        raise IsADirectoryError(f"{option} {str(p)!r} is a folder; give a file name")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise ValueError(f"{option} must name a {' or '.join(suffixes)} file; got {str(p)!r}")
    if p.is_symlink():
        raise FileExistsError(f"{option} {str(p)!r} is a link; writing there would replace the link, not the file it "
                              "names: give the file's own path or a new name")
    if p.is_dir():
        raise IsADirectoryError(f"{option} {str(p)!r} is a folder; give a file name")
    if p.exists():
        known = own(p) if own is not None else is_kind(p, p.suffix.lower())
        if not known:
            raise FileExistsError(f"{option} {str(p)!r} already exists and is not a file this command writes; it "
                                  "would be replaced: move it, or give a new name")
    return p


def check_output_folder(path: str | os.PathLike, option: str, names: tuple) -> pathlib.Path:
    """Refuse an output folder that holds anything but the files `names` this command writes
    there (each of its own kind), or that is a link or a file. A new or empty folder is fine."""
    p = pathlib.Path(path)
    if p.is_symlink():
        raise FileExistsError(f"{option} {str(p)!r} is a link; give the folder's own path")
    if p.is_dir() and owner_of(p) is not None:
        raise FileExistsError(f"{option} {str(p)!r} is {owner_of(p)}'s folder, which only its own commands write "
                              "into; give another folder (an agent's plots/ takes its plots)")
    run = holder_of(p, "a training run")
    if run is not None:
        raise FileExistsError(f"{option} {str(p)!r} lies in the training run {str(run)!r}, which only its own "
                              "commands write into; give a folder outside it")
    if p.exists() and not p.is_dir():
        raise FileExistsError(f"{option} {str(p)!r} is a file, not a folder")
    if p.is_dir():
        foreign = sorted(e.name for e in p.iterdir() if e.name not in names or e.is_symlink() or not e.is_file()
                         or not is_kind(e, e.suffix.lower()))
        if foreign:
            raise FileExistsError(f"{option} {str(p)!r} holds {', '.join(foreign[:5])}"
                                  f"{', ...' if len(foreign) > 5 else ''}, which this command does not write; "
                                  f"it writes {', '.join(names)} only into a new folder or one of its own")
    return p
