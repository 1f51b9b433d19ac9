"""Every measured number in README.md and in docs/PERFORMANCE.md's headline table (its first
table) is found in a committed data file that the text names beside it.

The text is cut into blocks: each table row is a block, each list item is a block, and so is
each paragraph (lines up to a blank line); fenced code is skipped. A block names the files it
links or writes as a path (in a link, in inline code, or as a glob such as
``docs/reproduce*/summary.md``); a table row and a list item also have the names of their
lead-in, the paragraph just above the table or list. A data file is a committed ``.json``,
``.md``, ``.txt`` or ``.csv`` under ``docs/``, ``benchmarks/`` or ``sweeps/`` whose name is not
in capitals (``STUDIES.md``, ``README.md`` and the other hand-written documents are prose, not
data).

A **result** is a number, outside fenced code and inline code, that

* has a decimal point or an exponent (``0.455``, ``5.0``, ``4.4e-16``), or
* has three or more significant digits, or a thousands separator (``283``, ``3,472``), or
* is a ratio, with ``×``, ``x`` or ``times`` written after it (``2.5×``, ``12×``, ``0.90x``), or
* is a duration in s, min or h (``282 s``, ``2 minutes``);

and is not a date, a year, a version (``jax 0.10.2``, ``Python 3.11.7``), a section, equation
or figure number, a clock rate in a CPU's name, a model's name (PUMA 560), or a bound, goal or
estimate written after a comparison sign or ``~`` (``< 0.01 N``, ``≥ 1,000,000``). Small counts
("19 of 20", "9 runs") and percentages without decimals are not results here.

A result is found in a file when the file holds a number that, printed at the result's
precision (its decimals, or its mantissa's for an exponent), is the result: 2.53 in the file
backs 2.5× in the text, 2.56 does not, and 4.998 backs 5.0 while 4.94 does not. A number in
kN, mm, ms, MiB or GiB may be held in N, m, s or bytes (a range or a spread, ``6.6-8.7 kN``,
``5.0 ± 1.2 kN``, shares its unit); ``k`` and ``M`` written against a number scale it; signs are
not compared (a sensitivity written +46 may be stored as 46.0). A ratio is also backed when it
is the quotient of two backed numbers printed in the same block (``12× (283 → 3,472 N)``).

Numbers that are parameters of the paper or of a scenario, not results, are in ``PARAMETERS``
with their unit or context, each with why. No JAX: the test reads text files only.
"""

import importlib.util
import json
import re
import subprocess
from decimal import ROUND_HALF_EVEN, ROUND_HALF_UP, Decimal, InvalidOperation
from fnmatch import fnmatch
from functools import cache
from pathlib import Path, PurePosixPath

ROOT = Path(__file__).resolve().parents[1]
DATA_SUFFIXES = {".json", ".md", ".txt", ".csv"}
DATA_TREES = ("docs", "benchmarks", "sweeps")

# Parameters of the paper or of a scenario, written with their unit or context so that the
# same digits elsewhere are still checked. Each is a set-up value, not a measurement.
PARAMETERS = [
    (r"4\.8 s\b", "the paper's horizon"),
    (r"4,800(?= (?:two-arm )?steps)", "the paper's horizon in 1 ms control steps"),
    (r"0\.1 ms\b", "the physics step or a tracing tolerance of a study"),
    (r"B = 1,024\b", "the bench's batch size"),
    (r"l = 0\.24 m\b", "the object study's shorter spring length"),
    (r"0\.1 m/rad\b", "the pose error's weight on rotation, a definition"),
    (r"0\.02 m/s\b", "kappa = 20 1/s times 1 mm, a unit conversion"),
    (r"tol 0\.05 N\b", "the boundary tracer's tolerance"),
    (r"Panda 1\.2×", "the arm study's payload scaling"),
    (r"UR5 2×", "the arm study's payload scaling"),
    (r"to 1e-10\b", "the tolerance the Pinocchio check asserts"),
]

_FENCE = re.compile(r"^\s*```")
_TABLE_RULE = re.compile(r"^\s*\|[\s:|-]+\|\s*$")
_LIST_ITEM = re.compile(r"^\s*(?:[*+-]|\d+\.)\s+")
_INLINE_CODE = re.compile(r"(`+)(.+?)\1", re.DOTALL)
_LINK = re.compile(r"!?\[([^\]]*)\]\(([^)\s]+)[^)]*\)")
_PATHLIKE = re.compile(r"[\w.*-]+(?:/[\w.*-]+)+\.(?:json|md|txt|csv|png|gif|py|ipynb|cff)\b"
                       r"|[\w*-]+\.(?:json|md|txt|csv)\b")
_NOT_RESULTS = re.compile("|".join([
    r"\b\d{4}-\d{2}-\d{2}\b",                                   # a date
    r"(?<![\d,.])(?:19|20)\d\d(?![\d,.])",                      # a year
    r"\b\d+\.\d+\.\d+\b",                                       # a version
    r"(?i:\b(?:python|jax|jaxlib|numpy|pinocchio|mujoco|optax|scipy)\s*[≥>=<]*\s*\d+(?:\.\d+)+)",
    r"(?i:\b(?:secs?\.|sections?|§|eqs?\.|figs?\.|tables?|notebook)\s*\(?\d+(?:\.\d+)*\)?)",
    r"\d+(?:\.\d+)?\s*GHz\b",                                   # a clock rate in a CPU's name
    r"PUMA\s+560",                                              # a model's name
    # a bound, a goal or an estimate: the number after a comparison sign or "~"
    r"(?:[<>≤≥~]=?|\bat most|\bat least)\s*\d[\d,]*(?:\.\d+)?(?:e[+-]?\d+)?[kM×x]?",
]))
_NUMBER = re.compile(r"(?<![\w.,/])(?P<sign>[+\-−±])?"
                     r"(?P<int>\d{1,3}(?:,\d{3})+|\d+)(?P<frac>\.\d+)?"
                     r"(?:[eE](?P<exp>[+\-−]?\d+))?"
                     r"(?P<suffix>[kM](?![A-Za-z])|[×x](?![A-Za-z])|\s+times\b)?"
                     r"(?![\w.]\d)(?P<unit>\s*(?:kN|mm|ms|MiB|GiB)\b)?"
                     r"(?P<duration>(?=\s*(?:s|min|minutes?|h|hours?)\b))?"
                     r"(?=(?:\s*[±–-]\s*[\d.]+\s*(?P<spread_unit>kN|mm|ms|MiB|GiB)\b)?)")
_FILE_NUMBER = re.compile(r"(?<![\w.])[+\-−]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?"
                          r"(?:[eE][+\-−]?\d+)?")
# a unit in the text and the factors from the file's unit to it
_UNIT_FACTORS = {"kN": (1, Decimal("0.001")), "mm": (1, 1000), "ms": (1, 1000),
                 "MiB": (1, Decimal(1) / 2 ** 20), "GiB": (1, Decimal(1) / 2 ** 30)}


@cache
def _committed() -> frozenset[str]:
    """The repository's tracked files (without git, every file of the data trees)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True,
                             capture_output=True).stdout
        names = [name for name in out.decode().split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        names = [str(p.relative_to(ROOT).as_posix()) for top in DATA_TREES
                 for p in (ROOT / top).rglob("*") if p.is_file()]
    return frozenset(names)


def _is_data(name: str) -> bool:
    path = PurePosixPath(name)
    return (path.suffix in DATA_SUFFIXES and path.parts[0] in DATA_TREES
            and not path.stem.isupper())


class Block:
    """A paragraph, list item, table row or heading, with the paragraph that leads into its list
    or table."""

    def __init__(self, doc: str, kind: str, line: int, text: str, lead: "Block | None" = None):
        self.doc, self.kind, self.line, self.end, self.text = doc, kind, line, line, text
        self.lead = lead

    def add(self, number: int, line: str) -> None:
        self.text += "\n" + line
        self.end = number

    def first_words(self) -> str:
        return " ".join(self.text.split()[:8])

    def named(self) -> set[str]:
        """The committed data files this block (and its lead-in) names."""
        names = set() if self.lead is None else self.lead.named()
        base = PurePosixPath(self.doc).parent
        targets = [m.group(2) for m in _LINK.finditer(self.text)]
        targets += _PATHLIKE.findall(self.text)
        for target in targets:
            target = target.split("#")[0]
            if not target or "://" in target:
                continue
            for candidate in {_normal(base / target), _normal(PurePosixPath(target))}:
                names |= {n for n in _committed() if _is_data(n) and fnmatch(n, candidate)}
        return names


def _normal(path: PurePosixPath) -> str:
    parts: list[str] = []
    for part in path.parts:
        if part == "..":
            if parts:
                parts.pop()
        elif part != ".":
            parts.append(part)
    return "/".join(parts)


def _lead(out: list[Block], number: int) -> Block | None:
    """The paragraph just above line `number` (touching it or one blank line above)."""
    if out and out[-1].kind == "paragraph" and out[-1].end >= number - 2:
        return out[-1]
    return None


def blocks(doc: str, text: str) -> list[Block]:
    """Table rows, list items, headings and paragraphs; fenced code is dropped."""
    out: list[Block] = []
    current: Block | None = None        # the paragraph or list item being gathered
    table_lead = list_lead = None
    in_fence = in_table = in_list = False
    for number, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            in_fence, current = not in_fence, None
            continue
        if in_fence:
            continue
        if not line.strip():
            current, in_table = None, False
            continue
        if line.lstrip().startswith("|"):
            if not in_table:
                table_lead, in_table = _lead(out, number), True
            current, in_list = None, False
            if not _TABLE_RULE.match(line):
                out.append(Block(doc, "row", number, line, table_lead))
            continue
        in_table = False
        if _LIST_ITEM.match(line):
            if not in_list:
                list_lead, in_list = _lead(out, number), True
            current = Block(doc, "item", number, line, list_lead)
            out.append(current)
        elif line.lstrip().startswith("#"):
            out.append(Block(doc, "heading", number, line))
            current, in_list = None, False
        elif current is not None:
            current.add(number, line)
        elif in_list and line[:1].isspace():   # a list item's next paragraph
            current = Block(doc, "item", number, line, list_lead)
            out.append(current)
        else:
            current, in_list = Block(doc, "paragraph", number, line), False
            out.append(current)
    return out


class Result:
    def __init__(self, match: re.Match):
        self.text = match.group(0).strip()
        digits = match.group("int").replace(",", "") + (match.group("frac") or "")
        self.digits = Decimal(digits)
        self.places = len(match.group("frac") or ".") - 1
        exp = match.group("exp")
        self.exp = None if exp is None else int(exp.replace("−", "-"))
        suffix = (match.group("suffix") or "").strip()
        self.scale = {"k": 1000, "M": 10 ** 6}.get(suffix, 1)
        self.ratio = suffix in ("×", "x", "times")
        self.unit = (match.group("unit") or match.group("spread_unit") or "").strip()
        self.separated = "," in match.group("int")
        self.duration = match.group("duration") is not None
        self.value = self.digits.scaleb(self.exp or 0) * self.scale

    def counts(self) -> bool:
        integer = str(self.digits).split(".")[0].lstrip("0").rstrip("0")
        return (self.places > 0 or self.exp is not None or self.ratio or self.separated
                or self.duration or len(integer) >= 3)

    def key(self) -> str:
        return str(self.digits) if self.exp is None else f"{self.digits}e{self.exp}"

    def printed(self, x: Decimal) -> set[str]:
        """x printed as this result is printed (both ways of rounding a half)."""
        out = set()
        step = Decimal(1).scaleb(-self.places)
        for rounding in (ROUND_HALF_UP, ROUND_HALF_EVEN):
            if self.exp is None:
                out.add(str((x / self.scale).quantize(step, rounding=rounding)))
            elif x != 0:
                shift = x.adjusted()
                mantissa = x.scaleb(-shift).quantize(step, rounding=rounding)
                if mantissa >= 10:       # 9.97e-16 printed as 1e-15
                    shift += 1
                    mantissa = x.scaleb(-shift).quantize(step, rounding=rounding)
                out.add(f"{mantissa}e{shift}")
        return out

    def found_in(self, numbers: frozenset[Decimal]) -> bool:
        key = self.key()
        factors = _UNIT_FACTORS.get(self.unit, (1,))
        return any(key in self.printed(x * factor) for x in numbers for factor in factors)

    def quotient_of(self, operands: list["Result"]) -> bool:
        """A ratio that is the quotient of two numbers printed in the same block."""
        key = self.key()
        return self.ratio and any(
            key in self.printed(a.value / b.value)
            for a in operands for b in operands if a is not b and b.value)


def results(block: Block) -> list[Result]:
    text = _LINK.sub(lambda m: m.group(1), block.text)
    text = _INLINE_CODE.sub(" ", text)
    for pattern, _why in PARAMETERS:
        text = re.sub(pattern, " ", text)
    text = _PATHLIKE.sub(" ", text)
    text = _NOT_RESULTS.sub(" ", text)
    return [r for r in (Result(m) for m in _NUMBER.finditer(text)) if r.counts()]


@cache
def file_numbers(name: str) -> frozenset[Decimal]:
    text = (ROOT / name).read_text(encoding="utf-8", errors="replace")
    out = set()
    for token in _FILE_NUMBER.findall(text):
        try:
            out.add(abs(Decimal(token.replace(",", "").replace("−", "-"))))
        except InvalidOperation:
            pass
    return frozenset(out)


def unbacked(doc: str, text: str, only=lambda block: True,
             exempt: dict[str, set[str]] | None = None) -> list[str]:
    """One line for each result that no data file its block names holds."""
    problems = []
    for block in blocks(doc, text):
        found = results(block) if only(block) else []
        if not found:
            continue
        allowed = next((numbers for start, numbers in (exempt or {}).items()
                        if block.text.lstrip().startswith(start)), set())
        names = sorted(block.named())
        numbers = [file_numbers(n) for n in names]
        backed = [r for r in found if any(r.found_in(held) for held in numbers)]
        for result in found:
            if result.text in allowed or result in backed:
                continue
            where = f"{doc}:{block.line} [{block.first_words()}]: {result.text}"
            if not names:
                problems.append(f"{where} (the block names no data file)")
            elif not result.quotient_of([r for r in backed if not r.ratio]):
                problems.append(f"{where} is in none of {', '.join(names)}")
    return problems


def _headline_table(text: str) -> str:
    """The first table of a document, with the paragraph just above it."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].lstrip().startswith("|")),
               len(lines))
    top = start
    while top > 0 and lines[top - 1].strip():
        top -= 1
    # keep line numbers: blank out what is not checked
    return "\n".join(line if top <= i < end else "" for i, line in enumerate(lines))


def test_readme_numbers_are_in_the_files_it_names():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    problems = unbacked("README.md", text)
    assert not problems, (
        f"{len(problems)} number(s) in README.md are in no committed data file named beside "
        "them; link the file that holds each, or take the value from one:\n"
        + "\n".join(problems))


def test_performance_headline_numbers_are_in_the_files_it_names():
    text = (ROOT / "docs" / "PERFORMANCE.md").read_text(encoding="utf-8")
    rows = [b for b in blocks("docs/PERFORMANCE.md", text) if b.kind == "row"]
    assert rows, "docs/PERFORMANCE.md has no table"
    first, end = rows[0].line, _table_end(rows)
    problems = unbacked("docs/PERFORMANCE.md", text,
                        only=lambda b: b.kind == "row" and first <= b.line < end)
    assert not problems, (
        f"{len(problems)} number(s) in docs/PERFORMANCE.md's headline table are in no committed "
        "data file named beside them:\n" + "\n".join(problems))


def _table_end(rows: list[Block]) -> int:
    """The line after the first table's last row."""
    line = rows[0].line
    for row in rows[1:]:
        if row.line > line + 2:      # the rule line is not a block
            break
        line = row.line
    return line + 1


def test_the_check_finds_what_it_should():
    """The rule itself, on made-up text: a rounded value passes, a near miss fails, a
    parameter, a date and a version are not results, a ratio may be the quotient of two
    numbers printed beside it."""
    block = blocks("README.md", "RMS 2.5× and 0.455 on 2026-12-19 with jax 0.10.2, B = 1,024, "
                   "PUMA 560, Sec. 4.2, ≥ 1,000,000 and 283 N, 5.0 ± 1.2 kN, 4.4e-16, 300k")[0]
    found = {r.text: r for r in results(block)}
    assert list(found) == ["2.5×", "0.455", "283", "5.0", "1.2 kN", "4.4e-16"]
    numbers = frozenset(Decimal(x) for x in ("2.53", "0.4551", "283.4", "4998", "1212.0",
                                             "4.43e-16"))
    assert all(r.found_in(numbers) for r in found.values())
    assert not found["2.5×"].found_in(frozenset({Decimal("2.56"), Decimal("25")}))
    assert not found["283"].found_in(frozenset({Decimal("283.6")}))
    assert not found["5.0"].found_in(frozenset({Decimal("4.94")}))
    quotient = blocks("README.md", "rose 12× (283 → 3,472 N), not 13×")[0]
    ratio, low, high, wrong = results(quotient)
    assert ratio.quotient_of([low, high]) and not wrong.quotient_of([low, high])


def test_performance_headline_is_rendered_from_its_run():
    """docs/PERFORMANCE.md's side-by-side block and benchmarks/side_by_side.md are the
    rendering of benchmarks/side_by_side.json by ``format_side_by_side``, not typed by hand,
    and the run names its commit and CPU."""
    spec = importlib.util.spec_from_file_location(
        "bench_tables", ROOT / "jaxbiman" / "bench" / "tables.py")
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)   # the module alone: no JAX
    doc = json.loads((ROOT / "benchmarks" / "side_by_side.json").read_text(encoding="utf-8"))
    env = doc["environment"]
    assert re.fullmatch(r"[0-9a-f]{40}", env.get("commit") or ""), "the run names no commit"
    assert re.fullmatch(r"[0-9a-f]{40}", doc["rev"]["commit"]), "the earlier commit is unnamed"
    assert env.get("processor"), "the run names no CPU"
    assert env.get("dirty") is False, "the run measured uncommitted code"
    for commit in (env["commit"], doc["rev"]["commit"]):
        known = subprocess.run(["git", "-C", str(ROOT), "merge-base", "--is-ancestor", commit,
                                "HEAD"], capture_output=True)
        assert known.returncode == 0, f"the run's commit {commit[:7]} is not in this history"
    expected = tables.format_side_by_side(doc)
    page = (ROOT / "docs" / "PERFORMANCE.md").read_text(encoding="utf-8")
    begin = "<!-- side-by-side: begin (written by benchmarks/side_by_side.py) -->\n"
    end = "<!-- side-by-side: end -->"
    assert begin in page and end in page, "docs/PERFORMANCE.md lost its side-by-side markers"
    block = page.split(begin, 1)[1].split(end, 1)[0]
    assert block == expected, ("docs/PERFORMANCE.md's headline differs from "
                               "benchmarks/side_by_side.json: run "
                               "`python benchmarks/side_by_side.py --render`")
    md = (ROOT / "benchmarks" / "side_by_side.md").read_text(encoding="utf-8")
    assert md.endswith(expected), "benchmarks/side_by_side.md differs from its JSON"
