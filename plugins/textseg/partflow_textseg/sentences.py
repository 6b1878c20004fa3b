"""The sentence data file (``sentences.toml`` beside this module): per suite task, the sentences training may use and
the held-out paraphrases it never sees."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from partflow.errors import DatasetError

SENTENCES_FILE = Path(__file__).with_name("sentences.toml")


@dataclass(frozen=True)
class TaskSentences:
    """One task's sentences: ``train`` (the task's own sentence first) and ``heldout`` (never trained on)."""

    suite: str
    task: str
    train: tuple[str, ...]
    heldout: tuple[str, ...]


def load_sentences(path: str | Path = SENTENCES_FILE) -> dict[tuple[str, str], TaskSentences]:
    """``(suite, task) -> TaskSentences`` from ``path``; a malformed file or a sentence in both splits is a
    :class:`~partflow.errors.DatasetError` naming the task."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read the sentence file ({exc})") from exc
    out: dict[tuple[str, str], TaskSentences] = {}
    for suite, tasks in document.items():
        if not isinstance(tasks, dict):
            raise DatasetError(f"{path}: [{suite}] must be a table of tasks")
        for task, entry in tasks.items():
            where = f"{path}: [{suite}.{task}]"
            if not isinstance(entry, dict) or set(entry) - {"train", "heldout"}:
                raise DatasetError(f"{where} must hold only the lists 'train' and 'heldout'")
            lists = {}
            for key in ("train", "heldout"):
                value = entry.get(key, [])
                if not isinstance(value, list) or not all(isinstance(s, str) and s.strip() for s in value):
                    raise DatasetError(f"{where} {key} must be a list of non-empty sentences")
                lists[key] = tuple(normalise(s) for s in value)
            if not lists["train"]:
                raise DatasetError(f"{where} needs at least one training sentence")
            both = set(lists["train"]) & set(lists["heldout"])
            if both:
                raise DatasetError(f"{where}: {sorted(both)} are in both train and heldout")
            out[(suite, task)] = TaskSentences(suite, task, lists["train"], lists["heldout"])
    return out


def normalise(sentence: str) -> str:
    """The form sentences are looked up and cached by: stripped, lower case, single spaces."""
    return " ".join(sentence.strip().lower().split())
