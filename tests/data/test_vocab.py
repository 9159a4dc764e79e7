"""The revtok-like tokenizer and the JSON word vocabulary."""

from __future__ import annotations

import json

import pytest

from moca_jax.data.schema import DataError
from moca_jax.data.tokenize import tokenize
from moca_jax.data.vocab import SPECIALS, UNK_ID, WordVocab


@pytest.mark.parametrize("text, tokens", [
    ("Walk to the table.", ["walk", "to", "the", "table", "."]),
    ("Don't go!", ["don", "'", "t", "go", "!"]),  # revtok splits contractions at the apostrophe
    ("Turn  left,\tthen\nright...", ["turn", "left", ",", "then", "right", ".", ".", "."]),
    ("Go to the 2nd drawer", ["go", "to", "the", "2", "nd", "drawer"]),
    ("Pay $5 (cash)", ["pay", "$", "5", "(", "cash", ")"]),
    ("  café ", ["café"]),
    ("", []),
])
def test_tokenize(text, tokens):
    assert tokenize(text) == tokens


def test_vocab_ids_order_and_unknowns(tmp_path):
    vocab = WordVocab.build([["the", "apple", "<<goal>>"], ["the", "sink", "<<stop>>"]])
    assert vocab.words[:5] == SPECIALS == ("<<pad>>", "<<seg>>", "<<goal>>", "<<stop>>", "<<unk>>")
    assert vocab.words[5:] == ("the", "apple", "sink")
    assert vocab.encode(["the", "sink", "zebra", "<<stop>>"]) == [5, 7, UNK_ID, 3]
    assert vocab.decode([5, 6]) == ["the", "apple"]

    path = tmp_path / "vocab.json"
    vocab.save(path)
    again = WordVocab.load(path)
    assert again == vocab and again.hash == vocab.hash
    assert WordVocab.build([["the", "sink"]]).hash != vocab.hash


def test_vocab_file_errors(tmp_path):
    path = tmp_path / "vocab.json"
    path.write_text(json.dumps({"words": ["a"]}))
    with pytest.raises(DataError, match=r"vocab\.json: expected a word vocabulary with format"):
        WordVocab.load(path)
    path.write_text('{"format": "moca-jax-word-vocab-1", "words": ["<<pad>>"')
    with pytest.raises(DataError, match=r"vocab\.json: not valid JSON"):
        WordVocab.load(path)
