"""The documents keep their promises: every relative link in README.md, docs/ and benchmarks/README.md
names a file that exists (and, for a Markdown file, a heading that exists), and every ``nestedctl``
command line they show names a command the CLI has, with options that command takes."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer
import typer.core

from nestedctl.cli import app

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = sorted([ROOT / "README.md", ROOT / "benchmarks" / "README.md", *(ROOT / "docs").rglob("*.md")])
DOC_IDS = [str(p.relative_to(ROOT)) for p in DOCUMENTS]

FENCE = re.compile(r"^(```|~~~)")
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^()\s]+)\)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")
#: Fenced blocks that hold no command lines (the others hold commands, usage lines and their output).
NOT_COMMANDS = {"python", "yaml", "json", "c", "bibtex"}


def _prose_and_blocks(text: str) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """The lines outside fenced code blocks, and each fenced block as (its language, its lines)."""
    prose: list[str] = []
    blocks: list[tuple[str, list[str]]] = []
    current: tuple[str, list[str]] | None = None
    for line in text.splitlines():
        if FENCE.match(line):
            if current is None:
                current = (line.strip("`~ ").lower(), [])
            else:
                blocks.append(current)
                current = None
        elif current is None:
            prose.append(line)
        else:
            current[1].append(line)
    return prose, blocks


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: the rendered text, lower case, punctuation dropped, spaces -> '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "").strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a Markdown file, with GitHub's -1, -2 ... for repeated headings."""
    prose, _ = _prose_and_blocks(path.read_text(encoding="utf-8"))
    seen: dict[str, int] = {}
    found = set()
    for line in prose:
        heading = re.match(r"#{1,6} (.+)", line)
        if heading:
            base = slug(heading.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            found.add(base if n == 0 else f"{base}-{n}")
    return found


def _links(path: Path) -> list[str]:
    prose, _ = _prose_and_blocks(path.read_text(encoding="utf-8"))
    text = INLINE_CODE.sub("", "\n".join(prose))
    return LINK.findall(text)


@pytest.mark.parametrize("doc", DOCUMENTS, ids=DOC_IDS)
def test_every_relative_link_names_a_file_and_heading_that_exist(doc: Path) -> None:
    broken = []
    for target in _links(doc):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        path, _, fragment = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target}: no heading #{fragment} in {dest.relative_to(ROOT)}")
    assert not broken, f"{doc.relative_to(ROOT)}: broken links: " + "; ".join(broken)


def _command_lines(path: Path) -> list[str]:
    """Every ``nestedctl ...`` command or usage line shown: in code blocks, and in inline code."""
    prose, blocks = _prose_and_blocks(path.read_text(encoding="utf-8"))
    lines = []
    for language, block in blocks:
        if language not in NOT_COMMANDS:
            joined = "\n".join(block).replace("\\\n", " ")
            lines += [ln for ln in joined.splitlines() if ln.lstrip().startswith("nestedctl ")]
    text = " ".join(" ".join(prose).split())
    lines += [code for _, code in INLINE_CODE.findall(text) if re.match(r"nestedctl [a-z]", code)]
    return lines


def _options(command: typer.core.TyperCommand) -> set[str]:
    return {opt for param in command.params for opt in (*param.opts, *param.secondary_opts)}


@pytest.mark.parametrize("doc", DOCUMENTS, ids=DOC_IDS)
def test_every_command_shown_exists_with_its_options(doc: Path) -> None:
    group = typer.main.get_command(app)
    assert isinstance(group, typer.core.TyperGroup)
    wrong = []
    for line in _command_lines(doc):
        words = shlex.split(line.split(" #")[0].split(" && ")[0], posix=True)
        name = words[1]
        command = group.commands.get(name)
        if command is None:
            wrong.append(f"{line!r}: no command {name!r}")
            continue
        options = _options(command)
        for word in words[2:]:
            option = word.strip("[]|").split("=")[0]
            if option.startswith("--") and option not in options:
                wrong.append(f"{line!r}: {name} has no option {option}")
    assert not wrong, f"{doc.relative_to(ROOT)}: " + "; ".join(wrong)


def test_the_documents_are_found() -> None:
    names = set(DOC_IDS)
    assert {"README.md", "benchmarks/README.md", "docs/README.md", "docs/commands.md", "docs/spec.md"} <= names
