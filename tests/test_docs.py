"""The documentation holds together: every "DESIGN §N" citation in the repository names a section
(and subsection) that docs/design.md has, and every relative link in README.md and docs/*.md
reaches a file (and a heading, when it names an anchor). Pure file reading: no process, no socket.

Citation forms found (in sitl/ agent/ gcs_tools/ bench/ tests/ docs/, README.md and every *.yaml):
    DESIGN §3                       section 3 exists ("## 3. ..." in docs/design.md)
    DESIGN §3 "Clock"               ... and "Clock" is the title of a heading inside section 3
    DESIGN §3 "Reset / teleport", "Clock"   each quoted name, a heading in section 3
    DESIGN "Reset in motion"        a heading anywhere in docs/design.md
    DESIGN §3 "serves every peer"   a quotation (it starts in lower case): these words are in section 3
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
CITING_DIRS = ("sitl", "agent", "gcs_tools", "bench", "tests", "docs")
CITING_SUFFIXES = {".py", ".md", ".yaml", ".yml"}

# "DESIGN", an optional "§N", then any quoted names ("A", "B") right after it
CITATION = re.compile(r'\bDESIGN(?:\.md)?(?:\s*§\s*(?P<section>\d+))?(?P<names>(?:,?\s*\\?"[^"\n]{1,80}\\?")*)')
QUOTED = re.compile(r'\\?"([^"\n\\]{1,80})\\?"')
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
SECTION = re.compile(r"^(\d+)\.\s")
LINK = re.compile(r"(?<!\\)\[(?:[^\]\n]*)\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


# -- design.md's outline ---------------------------------------------------------------------------

def strip_code(text: str) -> str:
    """The markdown without fenced code blocks and inline code spans (their text is not prose)."""
    text = re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def outline(text: str) -> dict[int, dict]:
    """Section number -> {"title", "headings": set of lower-cased subheading titles, "text"}."""
    sections: dict[int, dict] = {}
    current = None
    in_code = False
    for line in text.splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            in_code = not in_code
        m = None if in_code else HEADING.match(line)
        if m and len(m.group(1)) == 2:
            n = SECTION.match(m.group(2))
            current = int(n.group(1)) if n else None
            if current is not None:
                sections[current] = {"title": m.group(2), "headings": set(), "text": []}
            continue
        if current is None:
            continue
        if m and len(m.group(1)) > 2:
            sections[current]["headings"].add(plain(m.group(2)).lower())
        sections[current]["text"].append(line)
    for s in sections.values():
        s["text"] = " ".join(" ".join(s["text"]).split())
    return sections


def plain(markdown: str) -> str:
    """Heading text as read: links reduced to their text, emphasis and code marks removed."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", markdown)
    return re.sub(r"[*`]", "", text).strip()


def resolves(name: str, section: dict) -> bool:
    """A capitalized name is a subsection's title; a quotation in lower case, words of the section."""
    words = " ".join(name.split())
    if words[:1].islower():
        return words in section["text"]
    return words.lower() in section["headings"]


# -- citations -------------------------------------------------------------------------------------

def citing_files() -> list[Path]:
    files = [ROOT / "README.md"] if (ROOT / "README.md").exists() else []
    for d in CITING_DIRS:
        files += [p for p in sorted((ROOT / d).rglob("*")) if p.suffix in CITING_SUFFIXES and p.is_file()]
    files += sorted(p for p in ROOT.glob("*.y*ml") if p.is_file())
    return [p for p in files if ".venv" not in p.parts and p not in (DESIGN, Path(__file__).resolve())]


def citations(text: str) -> list[tuple[int | None, list[str], int]]:
    """(section or None, quoted names, line number) of every DESIGN citation in ``text``."""
    out = []
    for m in CITATION.finditer(text):
        section = int(m.group("section")) if m.group("section") else None
        names = QUOTED.findall(m.group("names") or "")
        if section is not None or names:
            out.append((section, names, text.count("\n", 0, m.start()) + 1))
    return out


def unresolved(text: str, sections: dict[int, dict]) -> list[str]:
    """Each citation in ``text`` that the outline does not hold, described."""
    whole = {"headings": set().union(*(s["headings"] for s in sections.values())) if sections else set(),
             "text": " ".join(s["text"] for s in sections.values())}
    missing = []
    for section, names, line in citations(text):
        if section is not None and section not in sections:
            missing.append(f"line {line}: DESIGN §{section} (no '## {section}.' section)")
            continue
        scope = sections[section] if section is not None else whole
        for name in names:
            if not resolves(name, scope):
                where = f"§{section}" if section is not None else "docs/design.md"
                kind = "words" if name[:1].islower() else "subsection"
                missing.append(f'line {line}: DESIGN {where} "{name}" (no such {kind})')
    return missing


def test_every_design_citation_resolves_to_docs_design_md():
    sections = outline(DESIGN.read_text(encoding="utf-8"))
    problems, n = [], 0
    for path in citing_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        n += len(citations(text))
        problems += [f"{path.relative_to(ROOT)}: {p}" for p in unresolved(text, sections)]
    assert n >= 40, f"only {n} DESIGN citations found: is the pattern still right?"
    assert not problems, "citations docs/design.md does not hold:\n" + "\n".join(problems)


def test_no_file_points_at_a_design_brief_outside_the_repository():
    outside = [f"{p.relative_to(ROOT)}:{i}" for p in citing_files()
               for i, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
               if re.search(r"(?<![\w/])DESIGN\.md", line)]
    assert not outside, "DESIGN.md is not in the repository; cite docs/design.md:\n" + "\n".join(outside)


def test_design_md_keeps_the_briefs_numbering_and_subsections():
    sections = outline(DESIGN.read_text(encoding="utf-8"))
    assert sorted(sections) == [1, 2, 3, 4, 5, 6]
    for n, name in [(3, "Control: the three coefficients"), (3, "Reset / teleport"), (3, "Reset in motion"),
                    (3, "Standard autopilot face"), (3, "Many vehicles in one process"), (3, "Clock"),
                    (5, "Many vehicles, many machines")]:
        assert name.lower() in sections[n]["headings"], (n, name)


@pytest.mark.parametrize("text, missing", [
    ('see DESIGN §3 "Clock" here', []),
    ('(DESIGN §3 "Reset / teleport", "Clock")', []),
    ('DESIGN "Reset in motion"', []),
    ('DESIGN §2', []),
    ('DESIGN §7', ["line 1: DESIGN §7 (no '## 7.' section)"]),
    ('x\nDESIGN §2 "Clock"', ['line 2: DESIGN §2 "Clock" (no such subsection)']),
    ('DESIGN §3 "serves every peer"', []),
    ('DESIGN §2 "serves every peer"', ['line 1: DESIGN §2 "serves every peer" (no such words)']),
    ('DESIGN §3 "Serves"', ['line 1: DESIGN §3 "Serves" (no such subsection)']),       # words, not a heading
    ('DESIGN "Nowhere at all"', ['line 1: DESIGN docs/design.md "Nowhere at all" (no such subsection)']),
    ('DESIGN §5\'s contract', []),
    ('the DESIGN brief', []),
])
def test_the_citation_check_itself(text, missing):
    sections = outline("# t\n## 2. Frames\nbody\n## 3. Endpoint\nIt serves every peer.\n### Clock\n"
                       "### Reset / teleport\n#### Reset in motion\n## 5. Pilot\n")
    assert unresolved(text, sections) == missing


# -- links -----------------------------------------------------------------------------------------

def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, only letters, digits, '_', '-' and spaces kept, spaces -> '-'."""
    text = plain(heading).lower()
    text = "".join(ch for ch in text if ch.isalnum() or ch in "_- ")
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown file, with GitHub's -1, -2 … suffixes for repeats."""
    seen: dict[str, int] = {}
    out = set()
    in_code = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            in_code = not in_code
            continue
        m = None if in_code else HEADING.match(line)
        if m:
            s = slug(m.group(2))
            out.add(s if s not in seen else f"{s}-{seen[s]}")
            seen[s] = seen.get(s, 0) + 1
    return out


def doc_files() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


def broken_links(path: Path, root: Path = ROOT) -> list[str]:
    broken = []
    for target in LINK.findall(strip_code(path.read_text(encoding="utf-8"))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):       # http:, https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(f"{target}: no file {dest.relative_to(root) if dest.is_relative_to(root) else dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.relative_to(root)}")
    return broken


def test_every_relative_link_in_the_readme_and_docs_resolves():
    problems = [f"{p.relative_to(ROOT)}: {b}" for p in doc_files() for b in broken_links(p)]
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_the_link_check_itself(tmp_path):
    (tmp_path / "a.md").write_text("# Title\n## The clock: real time & lockstep\n## Title\n")
    (tmp_path / "b.md").write_text(
        "[ok](a.md) [ok](a.md#title-1) [ok](a.md#the-clock-real-time--lockstep) [web](https://x.org/y)\n"
        "[self](#here)\n## Here\n`[code](missing.md)`\n```\n[fenced](missing.md)\n```\n"
        "[bad](missing.md) [bad anchor](a.md#nope)\n")
    assert broken_links(tmp_path / "b.md", tmp_path) == ["missing.md: no file missing.md",
                                                          "a.md#nope: no heading #nope in a.md"]


def test_the_readme_is_a_product_page():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    assert "make fly" in text and "make test" in text
