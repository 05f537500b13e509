"""The envelope shared by the project's JSON model files (``lfo-pfa``, ``lfo-cloner``).

A file is one JSON object with ``format``, ``version`` and ``sha256`` (of the canonical JSON of
everything else), so a truncated, edited or foreign file is refused with one clear line.
JSON only: nothing in a model file is ever unpickled or executed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path


def digest(content: dict) -> str:
    """SHA-256 of the canonical JSON of ``content``."""
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class FileKind:
    """How one kind of model file is named in messages and how users make a new one."""

    fmt: str            # the ``format`` field, e.g. "lfo-pfa"
    version: int
    noun: str           # "model file", "learner file"
    error: type         # the LfoError subclass raised
    make_hint: str      # how to make one, e.g. "train one with 'ros2 run lfo_recognizer train'"
    redo: str           # "retrain", "refit"
    reader: str         # "lfo_recognizer", "lfo_cloner"

    def seal(self, content: dict) -> dict:
        """``content`` with its format, version and checksum (in place, returned)."""
        content = {"format": self.fmt, "version": self.version, **content}
        content["sha256"] = digest(content)
        return content

    def check(self, data, source: str) -> dict:
        """``data`` if it is an intact file of this kind and version, else one clear error."""
        if not isinstance(data, dict) or data.get("format") != self.fmt:
            raise self.error(f"{source} is not an {self.fmt} {self.noun}; {self.make_hint}")
        if data.get("version") != self.version:
            raise self.error(f"{source} has {self.noun} version {data.get('version')!r}; this "
                             f"{self.reader} reads version {self.version}: {self.redo} it")
        if data.get("sha256") != digest({k: v for k, v in data.items() if k != "sha256"}):
            raise self.error(f"{source} fails its checksum (edited or corrupted); {self.redo} "
                             f"or restore it")
        return data

    def read(self, path: str | Path):
        """The parsed JSON of ``path`` (unchecked), or one clear error."""
        return read_json(path, self.noun, self.error, self.make_hint, self.redo, self.reader)


def read_json(path: str | Path, noun: str, error: type, make_hint: str, redo: str,
              reader: str):
    """The parsed JSON of a model file, with one-line errors for missing/unreadable/bad files."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{noun} {str(path)!r} does not exist; check the path or "
                    f"{make_hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {noun} {str(path)!r} ({exc.__class__.__name__}); give a "
                    f"{noun} written by {reader}") from None
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise error(f"{noun} {str(path)!r} is not valid JSON (truncated?); {redo} or "
                    f"restore it") from None


def write_json(path: str | Path, content: dict) -> Path:
    """Write a model file as compact JSON; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(content, separators=(",", ":")) + "\n", encoding="utf-8")
    return path
