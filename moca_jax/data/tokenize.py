"""Word tokenizer matching ALFRED's use of `revtok.tokenize`.

ALFRED lowercases each sentence, collapses whitespace, tokenizes it with revtok and strips the
space markers revtok leaves on each token (`w.strip().lower()`). revtok cuts a string at spaces
and wherever the Unicode category class changes; runs of letters (with combining marks), of
digits and of symbols stay together, while every punctuation character is a token of its own.
So `"don't"` -> `don ' t`, `"2nd"` -> `2 nd`, `"table."` -> `table .`, `"$5"` -> `$ 5`.

This module reimplements that rule (no dependency on revtok); `TOKENIZER_VERSION` is part of
every cache key built on it.
"""

from __future__ import annotations

import unicodedata

TOKENIZER_VERSION = "revtok-strip-1"

# revtok's class of a character: letters and marks join, then numbers, then symbols; each
# punctuation character stands alone; separators and control characters are never joined.
_CLASS = {"L": 7, "M": 7, "N": 5, "S": 3, "P": 1, "Z": -1, "C": -3}
_JOINS = 2  # classes above this value form multi-character tokens


def _char_class(ch: str) -> int:
    return _CLASS[unicodedata.category(ch)[0]]


def normalize(text: str) -> str:
    """ALFRED's `remove_spaces_and_lower`: collapse all whitespace to single spaces, lowercase."""
    return " ".join(text.split()).lower()


def tokenize(text: str) -> list[str]:
    """Tokens of one sentence, as ALFRED stores them (normalized, revtok-split, stripped)."""
    tokens: list[str] = []
    for chunk in normalize(text).split(" "):
        current: list[str] = []
        current_class = None
        for ch in chunk:
            cls = _char_class(ch)
            if current and cls == current_class and cls > _JOINS:
                current.append(ch)
                continue
            if current:
                tokens.append("".join(current))
            current, current_class = [ch], cls
        if current:
            tokens.append("".join(current))
    # revtok's markers are spaces, removed by ALFRED's strip(); a lone separator or control
    # character would strip to nothing, and an empty word carries no information.
    return [t for t in (t.strip() for t in tokens) if t]


__all__ = ["tokenize", "normalize", "TOKENIZER_VERSION"]
