"""Languages: which one the course speaks now, and the message catalogue.

The course has two editions, English (``en``) and Chinese (``zh``). Their
notebooks share every code cell (see :mod:`labkit.i18n.twins`), so what a code
cell prints, and the labels of a lab's controls, are translated here, through
one small catalogue keyed by the English text (``labkit/i18n/zh/*.json``)::

    from labkit.i18n import t
    print(t("recovery time {value:.2f} s", value=0.42))

The language is, first found:

1. the one :func:`set_language` chose (``labkit lab --lang zh`` calls it);
2. the ``LABKIT_LANG`` environment variable (``en`` or ``zh``);
3. ``zh`` when the notebook runs from a folder named ``zh`` (a kernel's working
   directory is its notebook's folder, so ``notebooks/zh/*.ipynb`` speak Chinese);
4. ``en``.

A message missing from the catalogue is shown in English (a test keeps the
catalogue complete). We use a JSON file rather than gettext so that the
catalogue needs no compile step and reads like the table it is.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

from labkit.errors import InvalidInputError, LabkitError

#: The editions, in the order the index lists them.
LANGUAGES = ("en", "zh")

#: Name of the folder that holds an edition's notebooks (``notebooks/zh``).
EDITION_DIR = {"zh": "zh"}

_chosen: str | None = None


def _validated(lang: str, where: str) -> str:
    code = str(lang).strip().lower()
    if code not in LANGUAGES:
        raise InvalidInputError(
            f"{where}: unknown language {lang!r}; use one of {', '.join(LANGUAGES)}"
        )
    return code


def set_language(lang: str | None) -> None:
    """Choose the language for this process (``None`` goes back to automatic).

    Raises
    ------
    InvalidInputError
        For a code other than ``"en"`` or ``"zh"``; the language is unchanged.
    """
    global _chosen
    _chosen = None if lang is None else _validated(lang, "set_language")


def _in_edition_folder(path: str | os.PathLike[str]) -> bool:
    return Path(path).name == EDITION_DIR["zh"]


def language() -> str:
    """The language the course speaks now (``"en"`` or ``"zh"``), see the module text."""
    if _chosen is not None:
        return _chosen
    env = os.environ.get("LABKIT_LANG", "").strip()
    if env:
        return _validated(env, "LABKIT_LANG")
    session = os.environ.get("JPY_SESSION_NAME", "")  # the notebook's path, in JupyterLab
    if session and _in_edition_folder(Path(session).parent):
        return "zh"
    try:
        if _in_edition_folder(Path.cwd()):
            return "zh"
    except OSError:  # the working directory was deleted under us
        pass
    return "en"


@functools.cache
def catalogue(lang: str) -> dict[str, str]:
    """The messages of ``lang`` keyed by their English text (empty for English).

    They are the union of ``labkit/i18n/<lang>/*.json``, one file per part of
    labkit (the course banner, the labs, the grader), so that each part keeps
    its own strings.

    Raises
    ------
    LabkitError
        When two files translate the same message.
    """
    if _validated(lang, "catalogue") == "en":
        return {}
    messages: dict[str, str] = {}
    for path in sorted(Path(__file__).with_name(lang).glob("*.json")):
        part = json.loads(path.read_text(encoding="utf-8"))
        twice = sorted(set(part) & set(messages))
        if twice:
            raise LabkitError(f"{path}: {twice[0]!r} is translated in another file too")
        messages.update(part)
    return messages


def t(message: str, /, lang: str | None = None, **fields: object) -> str:
    """Translate ``message`` (English) into the current language, then fill ``fields``.

    Parameters
    ----------
    message
        The English text, the catalogue's key; ``{name}`` fields are filled with
        :meth:`str.format` after translation.
    lang
        Translate into this language instead of :func:`language`.
    **fields
        Values of the message's fields.
    """
    text = catalogue(lang or language()).get(message, message)
    return text.format(**fields) if fields else text
