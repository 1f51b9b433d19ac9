"""The project's documents and code speak of the project, not of how it was made.

A reader has the repository, not the tracker or the work log it was built from: a sentence that
names a ticket number, a work stage, the machine it was written on as a deictic ("this" machine
without a model) or a sitting of work points at nothing they can open. Goals are stated as the
project's goals, machines by their CPU model and core count, past measurements by their date and
the file that holds them.

The patterns below are built from pieces, so that this file, which is scanned with the rest,
does not match itself. No JAX: the test reads text files only.
"""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".md", ".py", ".ipynb", ".txt", ".toml", ".json", ".cfg", ".yml", ".yaml",
                 ".tsv"}
FALLBACK_TREES = ("README.md", "docs", "jaxbiman", "tests", "notebooks", "sweeps", "benchmarks")

_ISSUE = "iss" + "ue"
_STOP = "st" + "op"
_SESSION = "sess" + "ion"
_VM = "V" + "M"
PROCESS_WORDS = re.compile("|".join([
    # a ticket number: "<ticket> 21", "(<ticket> 19)", "<ticket>-21" in an anchor, "<ticket>s 8"
    rf"\b{_ISSUE}s?[ -]#?\d+",
    # the ticket as an author: "the <ticket>'s goal"
    rf"\bthe {_ISSUE}'s\b",
    # a work stage: "this / the previous / the last two <stage>s"; a simulation or a loop that
    # stops, "start, stop", "stop gradient" are not matched
    rf"\b(?:this|last|previous|next|earlier|final)(?: (?:two|three|few|\d+))? {_STOP}s?\b",
    rf"\bthe {_STOP} before\b",
    # a sitting of work; pytest's session fixture and scope="session" are not matched
    rf"\b(?:same|this|earlier|previous|later) {_SESSION}(?![-\w])",
    # the machine as a virtual one of the work, not by its CPU: "this/the/a 2-core <vm>"
    rf"(?-i:\b{_VM}s?\b)",
]), re.IGNORECASE)


def _text_files() -> list[Path]:
    """The repository's tracked files and its untracked, unignored ones (a new document counts
    before it is committed), text kinds only; without git, the project's own trees."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard",
                              "-z"], cwd=ROOT, check=True, capture_output=True).stdout
        paths = [ROOT / name for name in out.decode().split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        paths = []
        for top in FALLBACK_TREES:
            base = ROOT / top
            paths += [base] if base.is_file() else sorted(base.rglob("*"))
    return sorted(p for p in set(paths) if p.suffix in TEXT_SUFFIXES and p.is_file())


def test_the_project_speaks_of_itself():
    hits = []
    for path in _text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        if not PROCESS_WORDS.search(text):
            continue
        for number, line in enumerate(text.splitlines(), 1):
            for match in PROCESS_WORDS.finditer(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {match.group(0)!r} in "
                            f"{line.strip()[:160]}")
    assert not hits, (
        f"{len(hits)} place(s) speak of how the project was developed, not of the project; "
        "state the goal as the project's, the machine by its CPU model and core count, a past "
        "measurement by its date and file:\n" + "\n".join(hits))
