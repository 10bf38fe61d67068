"""The repository stands on its own: no tracked text file points outside it or tells its development history.

Every file ``git ls-files`` lists (binary files and SVG pictures aside) is searched for

* a path or a note outside the repository: the parent checkout's shared folder, absolute paths into the
  development machine's work tree, the names of notes kept outside the repository;
* an issue number, a count of development sessions, and the words for the task description a change was
  written from.

A reference belongs to ``docs/`` (``docs/architecture.md``, ``docs/protocols.md``, ``docs/decisions.md``)
or, for a paper, to its title, authors, venue and DOI; a history belongs to the commit message. The
patterns are assembled at run time, so this file does not match them itself.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]

_ORDINALS = "first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth"
_NOTES = "|".join(re.escape(n + ".md") for n in ("ARCHI" + "TECTURE", "PRO" + "TOCOLS", "ST" + "ACK", "AN" + "CHORS"))
# (what it finds, the pattern); each word split so that this source never spells it out
PATTERNS: list[tuple[str, re.Pattern[str]]] = [
    ("a path outside the repository", re.compile(re.escape("/" + "work/") + "|" + re.escape("../" + "shared"))),
    ("a note kept outside the repository", re.compile(_NOTES)),
    ("a note kept outside the repository", re.compile(r"\b(design|architecture) " + "no" + "te", re.IGNORECASE)),
    ("an issue number", re.compile(r"\bis" + r"sue #?[0-9]+\b", re.IGNORECASE)),
    ("a development session", re.compile(rf"\b({_ORDINALS}) ses" + r"sion", re.IGNORECASE)),
    ("the task description", re.compile(r"\bthe " + r"brief\b", re.IGNORECASE)),
]


def offences(text: str) -> list[tuple[int, str, str]]:
    """(line number, what, the line) for every line of ``text`` that matches a pattern."""
    found = []
    for no, line in enumerate(text.splitlines(), 1):
        for what, pattern in PATTERNS:
            if pattern.search(line):
                found.append((no, what, line.strip()))
    return found


def tracked_text_files() -> dict[str, str]:
    """Path (relative to the repository root) -> text of every tracked file that is text and not an SVG."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=30).stdout
    files = {}
    for rel in out.decode().split("\0"):
        path = ROOT / rel
        if not rel or rel.endswith(".svg") or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            files[rel] = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
    return files


def test_no_tracked_file_points_outside_the_repository_or_tells_its_history() -> None:
    files = tracked_text_files()
    assert "README.md" in files
    assert not offences(Path(__file__).read_text()), "the check's own source must not match its patterns"
    report = [f"{rel}:{no}: {what}: {line}" for rel, text in sorted(files.items()) for no, what, line in offences(text)]
    assert not report, "say the reason or name docs/ instead:\n" + "\n".join(report)


def test_the_check_catches_a_planted_line() -> None:
    issue, session, brief = "is" + "sue", "ses" + "sion", "bri" + "ef"
    planted = {
        "a path outside the repository": f"see ../{'shared'}/design for the details",
        "a note kept outside the repository": f"as {'AN' + 'CHORS'}.md says",
        "an issue number": f"the reaction budget ({issue} 7)",
        "a development session": f"measured in the Sixth {session}",
        "the task description": f"as the {brief} asks",
    }
    for what, line in planted.items():
        text = f"clean line\n{line}\nanother clean line\n"
        assert (2, what, line) in offences(text), (what, line)
    assert offences("an issue of the tracker; a session directory; a brief stall; docs/protocols.md") == []
    assert offences(f"/{'work'}/shared/papers/000.txt")[0][1] == "a path outside the repository"
