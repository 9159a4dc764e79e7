"""ALFRED's `pp` numericalisation, one record per language annotation, cached beside the data.

For annotation `r` of a trajectory:
- `lang_goal`: tokens of `task_desc` + `<<goal>>`;
- `lang_instr`: one token list per `high_descs` sentence, then the sentence `[<<stop>>]`;
- `action_low`: the low actions' ids (`alfred_spec.ACTION_TO_ID`) with `<<stop>>` appended (T+1);
- `low_to_high_idx` (T+1; the stop takes the index of the final NoOp/End subgoal),
  `valid_interact`, MOCA's interaction class (`action_class`, 0 at non-interaction steps), the
  RLE `mask` of each interaction, and the targets `subgoal = low_to_high_idx / 25` and
  `progress = (i + 1) / (T + 1)`.

ALFRED's irregularities, handled as its preprocessor does:
- `high_pddl` without a final End: a `NoOp`/`End` subgoal is appended (ALFRED issue #97);
- `high_descs` one sentence short of the subgoals: the last two action segments are merged.
  With `fix_merged_high_idx` (ALFRED issue #84, the default) the merged actions take the
  earlier subgoal's index and the stop the next one, so indices stay contiguous and line up with
  the sentences; without it the plan's indices are kept, as MOCA's fork of ALFRED does.

Records live in `<traj_dir>/pp/ann_<r>.json` with a stamp (format version, vocabulary hash,
options, digest of the source file): a record whose stamp differs is rebuilt, never trusted.
`preprocess_root` also writes `<root>/<split>/pp_index.json` (lengths of every record) for
batching and `<root>/vocab.json`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from moca_jax.alfred_spec import (
    ACTION_TO_ID,
    CLASS_TO_ID,
    MAX_SUBGOALS,
    STOP,
    GOAL,
    class_label_from_object_id,
    has_interaction,
    interaction_object_id,
)
from moca_jax.data.schema import (
    DataError,
    SplitEntry,
    TrajRef,
    atomic_write_json,
    is_test_split,
    iter_split,
    load_splits,
    read_json,
    resolve_splits_file,
)
from moca_jax.data.tokenize import TOKENIZER_VERSION, tokenize
from moca_jax.data.vocab import WordVocab
from moca_jax.util import progress_bar

PP_FORMAT = "moca-jax-pp"
PP_VERSION = 1  # bump whenever the content of a record changes: old caches are then rebuilt
INDEX_FILE = "pp_index.json"
VOCAB_FILE = "vocab.json"


@dataclass(frozen=True)
class PPOptions:
    """Choices that change a record's content (part of its cache stamp)."""

    # ALFRED issue #84: contiguous subgoal indices after the off-by-one merge (False = MOCA's fork).
    fix_merged_high_idx: bool = True


def pp_path(traj_dir: str | os.PathLike, repeat_idx: int) -> Path:
    return Path(traj_dir) / "pp" / f"ann_{repeat_idx}.json"


def annotation_tokens(ann: dict) -> tuple[list[str], list[list[str]]]:
    """(goal tokens + `<<goal>>`, per-sentence tokens + the `[<<stop>>]` sentence)."""
    goal = tokenize(ann["task_desc"]) + [GOAL]
    instr = [tokenize(d) for d in ann["high_descs"]] + [[STOP]]
    return goal, instr


def numericalize(traj: dict, repeat_idx: int, vocab: WordVocab, *, source: str = "<traj>",
                 options: PPOptions = PPOptions(), test: bool = False) -> dict:
    """The pp record of one annotation of a validated trajectory."""
    anns = traj["turk_annotations"]["anns"]
    if not 0 <= repeat_idx < len(anns):
        raise DataError(f"{source}: turk_annotations.anns: no annotation {repeat_idx}; "
                        f"expected repeat_idx < {len(anns)}")
    ann = anns[repeat_idx]
    goal, instr = annotation_tokens(ann)
    record = {
        "task_id": traj["task_id"],
        "task_type": traj.get("task_type"),
        "repeat_idx": repeat_idx,
        "ann": {"goal": goal, "instr": instr},
        "num": {"lang_goal": vocab.encode(goal), "lang_instr": [vocab.encode(s) for s in instr]},
        "fixes": {"appended_end": False, "merged_last_two": False},
    }
    if test:
        return record

    high = traj["plan"]["high_pddl"]
    low = traj["plan"]["low_actions"]
    n_subgoals = len(high)  # incl. End once appended
    if high[-1]["planner_action"]["action"] != "End":
        n_subgoals += 1
        record["fixes"]["appended_end"] = True
    end_idx = n_subgoals - 1
    low_to_high = [a["high_idx"] for a in low] + [end_idx]

    n_sentences = len(ann["high_descs"])
    missing = (n_subgoals - 1) - n_sentences
    if missing == 1:
        # One sentence short: the last real subgoal's actions join the previous segment.
        record["fixes"]["merged_last_two"] = True
        if options.fix_merged_high_idx:
            last = end_idx - 1
            low_to_high = [h - 1 if h == last else h for h in low_to_high[:-1]] + [last]
    elif missing != 0:
        raise DataError(
            f"{source}: turk_annotations.anns[{repeat_idx}].high_descs: has {n_sentences} sentences "
            f"for {n_subgoals - 1} subgoals; expected {n_subgoals - 1} (or one fewer, ALFRED's known off-by-one)")

    actions, interact, classes, masks = [], [], [], []
    for t, a in enumerate(low):
        name = a["discrete_action"]["action"]
        actions.append(ACTION_TO_ID[name])
        if has_interaction(name):
            object_id = interaction_object_id(a)
            label = class_label_from_object_id(object_id)
            if label not in CLASS_TO_ID:
                key = "receptacleObjectId" if name == "PutObject" else "objectId"
                raise DataError(f"{source}: plan.low_actions[{t}].api_action.{key}: {object_id!r} gives class "
                                f"{label!r}; expected an object of MOCA's 119 classes (alfred_spec.CLASSES)")
            interact.append(1)
            classes.append(CLASS_TO_ID[label])
            masks.append(a["discrete_action"]["args"]["mask"])
        else:
            interact.append(0)
            classes.append(0)
            masks.append(None)
    actions.append(ACTION_TO_ID[STOP])
    interact.append(0)
    classes.append(0)
    masks.append(None)
    n = len(actions)
    record["num"].update({
        "action_low": actions,
        "low_to_high_idx": low_to_high,
        "valid_interact": interact,
        "action_class": classes,
        "mask": masks,
        "subgoal": [h / MAX_SUBGOALS for h in low_to_high],
        "progress": [(i + 1) / n for i in range(n)],
    })
    return record


def _stamp(vocab: WordVocab, options: PPOptions, source_digest: str) -> dict:
    return {"format": PP_FORMAT, "version": PP_VERSION, "tokenizer": TOKENIZER_VERSION,
            "vocab_hash": vocab.hash, "options": asdict(options), "source_sha1": source_digest}


def load_pp(path: str | os.PathLike, vocab_hash: str | None = None) -> dict:
    """Read a pp record; with `vocab_hash`, one numericalised with another vocabulary is an error."""
    rec = read_json(path, "pp record")
    if not isinstance(rec, dict) or not isinstance(rec.get("stamp"), dict) or rec["stamp"].get("format") != PP_FORMAT:
        raise DataError(f"{path}: not a pp record (expected format {PP_FORMAT!r}); "
                        "rerun `python -m moca_jax.data preprocess`")
    if vocab_hash is not None and rec["stamp"].get("vocab_hash") != vocab_hash:
        raise DataError(f"{path}: stamp.vocab_hash is {rec['stamp'].get('vocab_hash')}, expected {vocab_hash} "
                        "(numericalised with another vocabulary); rerun preprocessing")
    return rec


def _fresh(path: Path, stamp: dict) -> dict | None:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("stamp") == stamp else None


def _index_row(root: Path, ref: TrajRef, r: int, rec: dict) -> dict:
    num = rec["num"]
    goal_len = len(num["lang_goal"])
    instr_len = sum(len(s) for s in num["lang_instr"])
    row = {"task": ref.task, "repeat_idx": r,
           "pp": str(pp_path(ref.dir, r).relative_to(root)),
           "goal_len": goal_len, "instr_len": instr_len}
    if "action_low" in num:
        row["length"] = len(num["action_low"])
        row["task_type"] = rec["task_type"]
    return row


def preprocess_trajectory(ref: TrajRef, vocab: WordVocab, options: PPOptions = PPOptions(),
                          *, force: bool = False) -> tuple[list[dict], int]:
    """Ensure fresh pp records for the annotations `ref` lists; returns (records, number rebuilt)."""
    try:
        raw = ref.path.read_bytes()
    except FileNotFoundError:
        raise ref.missing() from None
    stamp = _stamp(vocab, options, hashlib.sha1(raw).hexdigest())
    records: dict[int, dict] = {}
    if not force:
        for r in ref.repeat_idxs:
            rec = _fresh(pp_path(ref.dir, r), stamp)
            if rec is not None:
                records[r] = rec
    stale = [r for r in dict.fromkeys(ref.repeat_idxs) if r not in records]
    if stale:
        traj = ref.load()
        test = is_test_split(ref.split)
        for r in stale:
            rec = numericalize(traj, r, vocab, source=str(ref.path), options=options, test=test)
            rec = {"stamp": stamp, "split": ref.split, "task": ref.task, **rec}
            atomic_write_json(pp_path(ref.dir, r), rec)
            records[r] = rec
    return [records[r] for r in ref.repeat_idxs], len(stale)


# ----------------------------------------------------------------------------------------------
# vocabulary


def _sha1_file(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


def build_vocab(root: str | os.PathLike, splits: dict[str, list[SplitEntry]], vocab_splits: Sequence[str],
                *, progress: bool = True, meta: dict | None = None) -> WordVocab:
    """Words in first-seen order over the annotations of `vocab_splits` (in the given order)."""
    root = Path(root)

    def token_lists():
        for split in vocab_splits:
            refs = list(iter_split(root, splits, split))
            for ref in progress_bar(refs, desc=f"vocab {split}", unit="traj", disable=not progress, leave=False):
                anns = ref.load()["turk_annotations"]["anns"]
                # ALFRED numericalises entry by entry in split-file order.
                for r in ref.repeat_idxs:
                    goal, instr = annotation_tokens(anns[r])
                    yield goal
                    for s in instr:
                        yield s

    return WordVocab.build(token_lists(), meta=meta)


def vocab_splits_for(mode: str, splits: dict[str, list[SplitEntry]], train_split: str = "train") -> list[str]:
    """`'train'`: the training split only; `'all'`: every split in file order (MOCA's pp.vocab)."""
    if mode == "train":
        return [train_split]
    if mode == "all":
        return list(splits)
    raise DataError(f"vocabulary source {mode!r}: expected 'train' or 'all'")


def ensure_vocab(root: Path, splits_file: Path, splits: dict[str, list[SplitEntry]], vocab_splits: Sequence[str],
                 *, progress: bool = True) -> WordVocab:
    """`<root>/vocab.json` if it was built from these splits of this split file, else build and save it."""
    meta = {"tokenizer": TOKENIZER_VERSION, "splits": list(vocab_splits), "splits_sha1": _sha1_file(splits_file)}
    path = root / VOCAB_FILE
    if path.is_file():
        try:
            vocab = WordVocab.load(path)
            if vocab.meta == meta:
                return vocab
        except DataError:
            pass  # unreadable: rebuilt below
    vocab = build_vocab(root, splits, vocab_splits, progress=progress, meta=meta)
    vocab.save(path)
    return vocab


# ----------------------------------------------------------------------------------------------
# a whole data root


@dataclass
class SplitIndex:
    """Every pp record of one split: paths (relative to `root`) and lengths, for batching."""

    root: Path
    split: str
    vocab_hash: str
    rows: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.rows)

    def to_json(self) -> dict:
        return {"format": PP_FORMAT + "-index", "version": PP_VERSION, "split": self.split,
                "vocab_hash": self.vocab_hash, "rows": self.rows}

    @classmethod
    def load(cls, root: str | os.PathLike, split: str) -> "SplitIndex":
        root = Path(root)
        path = root / split / INDEX_FILE
        data = read_json(path, "pp index (written by `python -m moca_jax.data preprocess`)")
        if not isinstance(data, dict) or data.get("version") != PP_VERSION or not isinstance(data.get("rows"), list):
            raise DataError(f"{path}: stale or foreign pp index (expected version {PP_VERSION}); rerun preprocessing")
        return cls(root, split, data["vocab_hash"], data["rows"])


@dataclass
class Preprocessed:
    vocab: WordVocab
    splits: dict[str, SplitIndex]
    rebuilt: int  # records written this time (the rest were fresh caches)


def preprocess_root(root: str | os.PathLike, splits_file: str | os.PathLike | None, splits: Sequence[str],
                    vocab: WordVocab | None = None, progress: bool = True, *, vocab_from: str = "train",
                    train_split: str = "train", options: PPOptions = PPOptions(),
                    force: bool = False) -> Preprocessed:
    """Numericalise every annotation of `splits`, building `<root>/vocab.json` first if needed.

    `vocab=None` builds (or reuses) the vocabulary from `vocab_from` ('train' or 'all' splits).
    Fresh cached records are reused; stale ones are rebuilt. Writes `<root>/<split>/pp_index.json`.
    """
    root = Path(root)
    splits_path = resolve_splits_file(root, splits_file)
    split_map = load_splits(splits_path)
    for split in splits:
        if split not in split_map:
            raise DataError(f"{splits_path}: has no split {split!r}; it has {', '.join(split_map)}")
    if vocab is None:
        vocab = ensure_vocab(root, splits_path, split_map, vocab_splits_for(vocab_from, split_map, train_split),
                             progress=progress)
    out: dict[str, SplitIndex] = {}
    rebuilt = 0
    for split in splits:
        index = SplitIndex(root, split, vocab.hash)
        refs = list(iter_split(root, split_map, split))
        for ref in progress_bar(refs, desc=f"preprocess {split}", unit="traj", disable=not progress):
            records, n = preprocess_trajectory(ref, vocab, options, force=force)
            rebuilt += n
            index.rows.extend(_index_row(root, ref, r, rec) for r, rec in zip(ref.repeat_idxs, records))
        atomic_write_json(root / split / INDEX_FILE, index.to_json())
        out[split] = index
    return Preprocessed(vocab, out, rebuilt)


def options_from_config(data_cfg) -> PPOptions:
    return PPOptions(fix_merged_high_idx=data_cfg.fix_merged_high_idx)


__all__ = [
    "PPOptions", "PP_VERSION", "numericalize", "preprocess_trajectory", "preprocess_root", "load_pp",
    "pp_path", "build_vocab", "ensure_vocab", "vocab_splits_for", "SplitIndex", "Preprocessed",
    "annotation_tokens", "options_from_config",
]
