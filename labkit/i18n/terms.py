"""The glossary as a terminology check: one Chinese term for each English term.

``docs/glossary.md`` has a table row per term: the English term, the Chinese
term the Chinese edition uses, renderings it does not use, a meaning and the
section. For a twin notebook (:mod:`labkit.i18n.twins`) this module reports

* a markdown cell whose English text uses a term while its translation uses
  neither the Chinese term nor the English one (the term was rendered some
  other way);
* any use of a "not used here" rendering.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from labkit.errors import LabkitError

_ROW = re.compile(r"^\|(?P<cells>.+)\|\s*$")
_PAREN = re.compile(r"\s*\(([^)]*)\)")
_CODE = re.compile(r"`[^`]*`|\$\$.*?\$\$|\$[^$]*\$|\]\([^)]*\)", re.S)


@dataclass(frozen=True)
class Term:
    """One glossary row."""

    english: str
    chinese: str
    avoid: tuple[str, ...]

    @property
    def english_core(self) -> str:
        """The English term without its parenthesis and backticks."""
        return _PAREN.sub("", self.english).replace("`", "").strip()

    @property
    def chinese_core(self) -> str:
        """The Chinese term without its parenthesis."""
        return _PAREN.sub("", self.chinese).strip() or self.chinese

    @property
    def accepted(self) -> tuple[str, ...]:
        """Texts that count as rendering the term: the Chinese, the English, abbreviations."""
        chinese = self.chinese_core
        extra = [p.strip() for p in _PAREN.findall(self.english) + _PAREN.findall(self.chinese)]
        return tuple(x for x in (chinese, self.english_core, *extra) if x)

    def pattern(self) -> re.Pattern[str]:
        """Where the English text uses the term (any case, plural, space or hyphen)."""
        words = [re.escape(w) for w in re.split(r"[\s-]+", self.english_core)]
        body = r"[\s-]+".join(words)
        return re.compile(rf"(?<![\w-]){body}(?:s|es)?(?![\w-])", re.I)


def glossary_path() -> Path:
    """``docs/glossary.md`` of the repository this labkit was installed from."""
    return Path(__file__).resolve().parents[2] / "docs" / "glossary.md"


@functools.cache
def load(path: Path | None = None) -> tuple[Term, ...]:
    """The glossary's terms.

    Raises
    ------
    LabkitError
        When the file is missing, has no table, or gives a term two Chinese
        renderings or two terms the same row.
    """
    path = Path(path or glossary_path())
    if not path.is_file():
        raise LabkitError(f"{path}: no glossary (the terminology check needs docs/glossary.md)")
    terms: list[Term] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        match = _ROW.match(line)
        if not match or line.startswith("|---") or line.startswith("| English |"):
            continue
        cells = [c.strip() for c in match["cells"].split("|")]
        if len(cells) < 5:
            raise LabkitError(f"{path}: row {line!r} has fewer than five columns")
        english, chinese, avoid = cells[0], cells[1], cells[2]
        if " / " in chinese:
            raise LabkitError(
                f"{path}: {english!r} has two Chinese renderings ({chinese}); keep one in the "
                "中文 column and put the other under 'Not used here'"
            )
        terms.append(
            Term(english, chinese, tuple(a.strip() for a in avoid.split("/") if a.strip()))
        )
    seen: dict[str, str] = {}
    for term in terms:
        key = term.english_core.lower()
        if key in seen and seen[key] != term.chinese:
            raise LabkitError(
                f"{path}: {term.english_core!r} is rendered both {seen[key]} and {term.chinese}"
            )
        seen[key] = term.chinese
    if not terms:
        raise LabkitError(f"{path}: no glossary table found")
    return tuple(terms)


def _prose(text: str) -> str:
    return _CODE.sub(" ", text)


def cell_problems(english: str, chinese: str, where: str, terms: tuple[Term, ...]) -> list[str]:
    """The terminology problems of one translated markdown cell."""
    out = []
    prose = _prose(english)
    for term in terms:
        for bad in term.avoid:
            if bad in chinese:
                out.append(
                    f"{where}: uses {bad!r} for {term.english_core!r}; write {term.chinese_core}"
                )
        if "`" in term.english:
            continue  # code names stay as they are
        if term.pattern().search(prose) and not any(a in chinese for a in term.accepted):
            out.append(
                f"{where}: the English uses {term.english_core!r}; write {term.chinese_core} "
                f"(or keep the English term), not another rendering"
            )
    return out
