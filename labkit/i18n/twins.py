"""Twin notebooks: a Chinese notebook that can never drift from its English source.

``notebooks/zh/X.ipynb`` is the twin of ``notebooks/X.ipynb`` (and
``solutions/zh/`` of ``solutions/``): the same cells in the same order with the
same ids, every code cell identical, every markdown cell a translation. Two
checksums keep them honest:

* the twin's ``metadata.labkit_i18n.en_sha256`` is the digest of the whole
  English notebook it was last synced with, so an English edit without a
  ``sync`` is caught;
* each translated markdown cell's ``metadata.labkit_i18n.en_sha256`` is the
  digest of the English cell it translates, so a ``sync`` after an English edit
  marks exactly the cells whose translation is now stale.

The translator's loop (``labkit i18n --help``)::

    labkit i18n sync notebooks/S2_01_mjpc_planners.ipynb    # create or update the twin
    labkit i18n export notebooks/zh/S2_01_mjpc_planners.ipynb -o S2_01.md
    # ... translate the stale and new cells in S2_01.md ...
    labkit i18n import notebooks/zh/S2_01_mjpc_planners.ipynb S2_01.md
    labkit i18n check                                        # what the tests check
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from labkit.errors import LabkitError

KEY = "labkit_i18n"

#: Folders whose notebooks have twins, relative to the repository root.
EDITIONS = ("notebooks", "solutions")

#: Export-file marker before each markdown cell.
MARKER = re.compile(r"^<!-- labkit-i18n cell=(?P<id>\S+) (?P<state>\w+) -->[ \t]*$", re.M)

_CJK = re.compile(r"[\u3400-\u9fff]")
_WORD = re.compile(r"[A-Za-z]{4,}")
_LINK = re.compile(r"\]\((?P<target>[^)\s]+)\)")
_CODE = re.compile(r"`[^`]*`|\$\$.*?\$\$|\$[^$]*\$", re.S)


def digest(text: str) -> str:
    """The SHA-256 hex digest of ``text`` (UTF-8)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def notebook_digest(nb: nbformat.NotebookNode) -> str:
    """The digest of an English notebook's cells: their type, id and source, in order."""
    cells = [[c.cell_type, c.get("id"), c.source] for c in nb.cells]
    return digest(json.dumps(cells, ensure_ascii=False))


def twin_path(english: Path) -> Path:
    """``notebooks/X.ipynb`` -> ``notebooks/zh/X.ipynb``."""
    english = Path(english)
    return english.parent / "zh" / english.name


def english_path(twin: Path) -> Path:
    """``notebooks/zh/X.ipynb`` -> ``notebooks/X.ipynb``."""
    twin = Path(twin)
    if twin.parent.name != "zh":
        raise LabkitError(f"{twin} is not in a zh/ folder, so it is not a Chinese twin")
    return twin.parent.parent / twin.name


def english_notebooks(root: Path) -> list[Path]:
    """Every English notebook that must have a twin, under the repository ``root``."""
    return [p for folder in EDITIONS for p in sorted((Path(root) / folder).glob("*.ipynb"))]


def read(path: Path) -> nbformat.NotebookNode:
    """Read a notebook, with a clear error for a missing or broken file."""
    path = Path(path)
    if not path.is_file():
        raise LabkitError(f"{path}: no such notebook")
    try:
        return nbformat.read(path, as_version=4)
    except Exception as exc:
        raise LabkitError(f"{path}: not a readable notebook ({exc})") from None


def write(nb: nbformat.NotebookNode, path: Path) -> None:
    """Write a notebook the way JupyterLab does (one-space indent, final newline)."""
    nbformat.validate(nb)
    text = nbformat.writes(nb)
    Path(path).write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")


def _info(cell: nbformat.NotebookNode) -> dict:
    return cell.get("metadata", {}).get(KEY, {})


@dataclass
class SyncReport:
    """What :func:`sync` did to one twin."""

    twin: Path
    created: bool = False
    new: list[str] = field(default_factory=list)  # markdown cells with no translation yet
    stale: list[str] = field(default_factory=list)  # translations of an older English text

    def __str__(self) -> str:
        state = "created" if self.created else "synced"
        todo = []
        if self.new:
            todo.append(f"{len(self.new)} to translate")
        if self.stale:
            todo.append(f"{len(self.stale)} stale ({', '.join(self.stale)})")
        return f"{self.twin}: {state}" + (f"; {'; '.join(todo)}" if todo else "; up to date")


def sync(english: Path) -> SyncReport:
    """Create or update the twin of ``english``: copy its code, keep the translations.

    Code and raw cells are copied from the English notebook (outputs cleared);
    a markdown cell keeps its translation when the twin has a cell with that
    id, and otherwise starts as the English text, to be translated. The
    twin's notebook checksum is set to the English notebook's.

    Raises
    ------
    LabkitError
        When the English notebook is missing or has cells without ids.
    """
    english = Path(english)
    en = read(english)
    missing_ids = [i for i, c in enumerate(en.cells) if not c.get("id")]
    if missing_ids:
        raise LabkitError(
            f"{english}: cells {missing_ids} have no id; open and save it in JupyterLab 4 "
            "(nbformat 4.5 gives every cell an id) and sync again"
        )
    path = twin_path(english)
    report = SyncReport(path, created=not path.exists())
    old = {} if report.created else {c.get("id"): c for c in read(path).cells}
    zh = copy.deepcopy(en)
    for i, cell in enumerate(zh.cells):
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
            continue
        if cell.cell_type != "markdown":
            continue
        prev = old.get(cell.id)
        if prev is not None and prev.cell_type == "markdown" and _info(prev).get("en_sha256"):
            kept = copy.deepcopy(cell)  # the English cell's metadata and tags ...
            kept.source = prev.source  # ... with the translation
            kept.metadata[KEY] = _info(prev)
            kept.pop("attachments", None)
            if "attachments" in prev:
                kept["attachments"] = prev["attachments"]
            zh.cells[i] = kept
            if _info(prev)["en_sha256"] != digest(cell.source):
                report.stale.append(cell.id)
        else:
            report.new.append(cell.id)
    zh.metadata[KEY] = {
        "lang": "zh",
        "twin_of": f"../{english.name}",
        "en_sha256": notebook_digest(en),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    write(zh, path)
    return report


def export(twin: Path, only_todo: bool = False) -> str:
    """The twin's markdown cells as one text file to translate (see :func:`import_text`).

    Each cell follows a ``<!-- labkit-i18n cell=ID STATE -->`` line, STATE being
    ``done``, ``stale`` or ``new``; a stale or new cell shows the current English
    text, which the translator replaces.
    """
    twin = Path(twin)
    zh, en = read(twin), read(english_path(twin))
    english = {c.id: c.source for c in en.cells}
    parts = []
    for cell in zh.cells:
        if cell.cell_type != "markdown":
            continue
        recorded = _info(cell).get("en_sha256")
        state = (
            "new"
            if not recorded
            else "done"
            if recorded == digest(english.get(cell.id, ""))
            else "stale"
        )
        if only_todo and state == "done":
            continue
        text = cell.source if state == "done" else english.get(cell.id, cell.source)
        parts.append(f"<!-- labkit-i18n cell={cell.id} {state} -->\n{text.strip()}\n")
    return "\n".join(parts)


def import_text(twin: Path, text: str) -> list[str]:
    """Put translated cells (the format of :func:`export`) into the twin; mark them done.

    Returns
    -------
    list of str
        The ids of the cells written.

    Raises
    ------
    LabkitError
        For a cell id the twin does not have, a code cell's id, or text without
        any marker; the twin is left unchanged.
    """
    twin = Path(twin)
    zh, en = read(twin), read(english_path(twin))
    english = {c.id: c.source for c in en.cells}
    marks = list(MARKER.finditer(text))
    if not marks:
        raise LabkitError("no '<!-- labkit-i18n cell=ID ... -->' markers in the text to import")
    cells = {c.id: c for c in zh.cells}
    written = []
    for mark, nxt in zip(marks, [*marks[1:], None], strict=True):
        cid = mark["id"]
        body = text[mark.end() : nxt.start() if nxt else len(text)].strip("\n")
        cell = cells.get(cid)
        if cell is None or cell.cell_type != "markdown" or cid not in english:
            raise LabkitError(f"{twin}: no markdown cell with id {cid!r}; export again")
        cell.source = body.rstrip()
        cell.metadata[KEY] = {"en_sha256": digest(english[cid])}
        written.append(cid)
    write(zh, twin)
    return written


def _prose(text: str) -> str:
    return _CODE.sub(" ", text)


def problems(twin: Path) -> list[str]:
    """Everything that makes ``twin`` differ from what its English notebook needs.

    Checks the notebook checksum, cell count, order, ids and types, the code
    cells (source and tags), that every markdown cell is translated from the
    current English text and contains Chinese, uses the glossary's terms
    (:mod:`labkit.i18n.terms`), and that relative links resolve (to the
    Chinese twin where one exists).
    """
    from labkit.i18n.terms import cell_problems, load

    twin = Path(twin)
    english = english_path(twin)
    if not english.is_file():
        return [f"{twin}: its English notebook {english} does not exist"]
    zh, en = read(twin), read(english)
    out = []
    recorded = zh.metadata.get(KEY, {}).get("en_sha256")
    if recorded != notebook_digest(en):
        out.append(
            f"{twin}: {english.name} changed since the twin was synced; run "
            f"`labkit i18n sync {english}` and translate the cells it reports"
        )
    shape_en = [(c.cell_type, c.get("id")) for c in en.cells]
    shape_zh = [(c.cell_type, c.get("id")) for c in zh.cells]
    if shape_en != shape_zh:
        out.append(f"{twin}: cells, their order, ids or types differ from {english.name}")
        return out
    for i, (c_en, c_zh) in enumerate(zip(en.cells, zh.cells, strict=True)):
        where = f"{twin}, cell {i} ({c_en.id})"
        if c_zh.metadata.get("tags", []) != c_en.metadata.get("tags", []):
            out.append(f"{where}: tags differ from the English cell; run `labkit i18n sync`")
        if c_en.cell_type == "code":
            if c_zh.source != c_en.source:
                out.append(f"{where}: code differs from the English cell")
            continue
        if c_en.cell_type != "markdown":
            continue
        if _info(c_zh).get("en_sha256") != digest(c_en.source):
            out.append(f"{where}: not translated from the current English text")
        elif _WORD.search(_prose(c_en.source)) and not _CJK.search(c_zh.source):
            out.append(f"{where}: no Chinese in it")
        else:
            out.extend(cell_problems(c_en.source, c_zh.source, where, load()))
        out.extend(_link_problems(twin, c_zh.source, where))
    return out


def _link_problems(twin: Path, text: str, where: str) -> list[str]:
    out = []
    for match in _LINK.finditer(text):
        target = match["target"].split("#")[0]
        if not target or re.match(r"^[a-z]+:", target):
            continue  # an anchor or an absolute URL
        path = (twin.parent / target).resolve()
        if not path.exists():
            out.append(f"{where}: link {target} does not resolve")
        elif (
            path.suffix == ".ipynb"
            and path.parent.name != "zh"
            and twin_path(path).exists()
            and twin.name != "00_index.ipynb"
        ):
            out.append(f"{where}: link {target} goes to the English notebook; use its twin")
    return out
