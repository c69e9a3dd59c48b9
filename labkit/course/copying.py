"""A student's copy of the course: copied once, then updated without touching their work.

The checksums are the ones ``python -m labkit.grading generate`` stamps on
the exercises it writes (:func:`labkit.grading.generate.with_checksum`): a
copied notebook carries the checksum of its own content and name, so a later
update can tell a notebook the student never changed (rewritten with the
new version) from one they edited, ran or saved (kept as it is).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from labkit.errors import LabkitError


def writable(folder: Path) -> bool:
    """True when ``folder`` is a directory this user can write into."""
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


@dataclass
class CourseCopy:
    """What :func:`copy_course` did to a student's course folder (paths in that folder)."""

    #: Files that were missing and were copied.
    copied: list[Path] = field(default_factory=list)
    #: Notebooks the student had not changed, rewritten with the shipped version.
    updated: list[Path] = field(default_factory=list)
    #: Notebooks the student changed (edited, ran, saved): left as they are.
    kept: list[Path] = field(default_factory=list)
    #: Untouched notebooks the course no longer ships, deleted.
    removed: list[Path] = field(default_factory=list)

    def __bool__(self) -> bool:
        """True when a file was written or deleted."""
        return bool(self.copied or self.updated or self.removed)

    def summary(self, target: Path) -> str:
        """One line for the terminal."""
        parts = [f"{len(self.copied)} copied", f"{len(self.updated)} updated"]
        if self.removed:
            parts.append(f"{len(self.removed)} removed")
        parts.append(f"{len(self.kept)} of yours kept as they are")
        return f"labkit course: {target}: " + ", ".join(parts)


def _stamped(src: Path) -> str | None:
    """The text of shipped notebook ``src`` with its checksum, or None if it is not one.

    The checksum is the one ``python -m labkit.grading generate`` stamps on
    exercises: a later update rewrites a copy only while the checksum still
    matches, that is, while the student has not changed it.
    """
    from labkit.grading.generate import parse_notebook, with_checksum
    from labkit.grading.registry import GradingError

    try:
        nb = parse_notebook(src.read_bytes(), str(src))
    except GradingError:
        return None
    # with_checksum hashes the notebook before it adds ``metadata.labkit``; a
    # notebook without one would never match its own checksum again.
    nb.metadata.setdefault("labkit", {})
    return with_checksum(nb, src.name)


def _course_files(source: Path) -> list[tuple[Path, Path]]:
    """``(file, path relative to source)`` for the course material under ``source``."""
    found = []
    for src in sorted(source.rglob("*")):
        rel = src.relative_to(source)
        if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
            continue
        if rel.name == "conftest.py" or not src.is_file():  # test set-up, not course material
            continue
        found.append((src, rel))
    return found


def copy_notebooks(source: Path, target: Path, done: CourseCopy | None = None) -> CourseCopy:
    """Copy or update the course notebooks of ``source`` in ``target``; keep the student's work.

    A missing file is copied. A notebook copied earlier is rewritten with the
    shipped version only when the student has not changed it (its checksum,
    :func:`labkit.grading.generate.untouched`); an unchanged one the course
    no longer ships is deleted; anything else is left alone.

    Parameters
    ----------
    source
        The folder holding the shipped notebooks.
    target
        The user's course folder (created if needed).
    done
        A report to add to (default: a new one).

    Returns
    -------
    CourseCopy
        What was copied, updated, kept and removed.

    Raises
    ------
    LabkitError
        When ``target`` cannot be created or written.
    """
    from labkit.grading.generate import untouched

    done = CourseCopy() if done is None else done
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LabkitError(f"cannot create the course folder {target}: {exc}; pass --dir") from exc
    if not writable(target):
        raise LabkitError(f"the course folder {target} is not writable; pass --dir")
    shipped: set[Path] = set()
    for src, rel in _course_files(source):
        dst = target / rel
        shipped.add(rel)
        text = _stamped(src) if src.suffix == ".ipynb" else None
        if dst.exists() and (text is None or not untouched(dst)):
            if text is not None and dst.read_text(encoding="utf-8") != text:
                done.kept.append(dst)
            continue
        if dst.exists() and dst.read_text(encoding="utf-8") == text:
            continue  # already the shipped version
        dst.parent.mkdir(parents=True, exist_ok=True)
        (done.updated if dst.exists() else done.copied).append(dst)
        if text is None:
            shutil.copy2(src, dst)
            dst.chmod(dst.stat().st_mode | 0o200)  # wheels may install read-only files
        else:
            dst.write_text(text, encoding="utf-8")
    for old in sorted(target.rglob("*.ipynb")):
        rel = old.relative_to(target)
        if rel not in shipped and not any(p.startswith(".") for p in rel.parts) and untouched(old):
            old.unlink()
            done.removed.append(old)
    return done
