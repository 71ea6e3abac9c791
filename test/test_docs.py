"""The documentation holds together: the README stays a front door (at most 200 lines), every
relative link and image of README.md and docs/*.md points to a file that exists (and a ``#anchor``
to a heading or ``<a id>`` of it), the paths, module names and commands the pages name exist, and
the parameter table of docs/node.md is the one the parameter schema generates."""

import importlib.util
import re
from pathlib import Path

import pytest

from maptr_ros.tools import param_table

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
OWN_PAGES = [p for p in PAGES if p.name not in ("lanes.md", "DESIGN.md")]
"""Pages whose every path and command is checked (the others: their links only)."""

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _prose(text: str) -> str:
    return FENCE.sub("", text)


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces as ``-``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a page: its headings' slugs (``-1``, ``-2`` for repeats) and ``<a id>``s."""
    text = path.read_text()
    seen: dict[str, int] = {}
    out = set(re.findall(r'<a id="([^"]+)"', text))
    for line in _prose(text).splitlines():
        m = re.match(r"^#{1,6} (.+)$", line)
        if m:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            seen[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return out


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; move sections into docs/"
    text = "\n".join(lines)
    for command in ("bash scripts/demo.sh", "bash scripts/test.sh"):
        assert command in text
    for page in PAGES[1:]:
        assert f"(docs/{page.name})" in text, f"README's index does not link docs/{page.name}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page):
    problems = []
    for target in LINK.findall(_prose(page.read_text())):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            problems.append(f"{target}: no file {dest.relative_to(ROOT) if ROOT in dest.parents else dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{target}: no heading or <a id> '{anchor}' in {dest.name}")
    assert not problems, f"{page.name}: " + "; ".join(problems)


PATH = re.compile(r"(?<![\w/.$~-])((?:maptr_ros|bench|test|scripts|config|docs|launch|msg_defs)/[\w./*-]*\w)")


@pytest.mark.parametrize("page", OWN_PAGES, ids=lambda p: p.name)
def test_named_paths_modules_and_commands_exist(page):
    text = page.read_text()
    setup = (ROOT / "setup.py").read_text()
    scripts = set(re.findall(r'"([\w-]+) = maptr_ros[\w.]*:main"', setup))
    missing = [
        p
        for p in dict.fromkeys(PATH.findall(text))
        if not (ROOT / p).exists()
        and not ("*" in p and any(ROOT.glob(p)))
        and not (p.startswith("maptr_ros/") and (ROOT / p.removeprefix("maptr_ros/")).exists())
    ]  # maptr_ros/msg_defs/...: the clone of this repository in a Jazzy workspace's src/
    assert not missing, f"{page.name} names paths that do not exist: {missing}"
    modules = set(re.findall(r"-m (maptr_ros(?:\.\w+)+)", text))
    gone = [m for m in sorted(modules) if importlib.util.find_spec(m) is None]
    assert not gone, f"{page.name} runs modules that do not exist: {gone}"
    commands = set(re.findall(r"(?<![\w/.-])(maptr-[a-z0-9]+(?:-[a-z0-9]+)*)", text))
    unknown = sorted(c for c in commands if c not in scripts)
    assert not unknown, f"{page.name} names commands setup.py does not install: {unknown}"


def test_parameter_table_is_generated_from_the_schema():
    """docs/node.md's table is exactly what the schema gives; when the schema changes, regenerate:
    ``.venv/bin/python -m maptr_ros.tools.param_table --write docs/node.md``."""
    text = (ROOT / "docs" / "node.md").read_text()
    assert param_table.table_in(text, "docs/node.md") == param_table.render(), (
        "docs/node.md: the parameter table is stale: run "
        ".venv/bin/python -m maptr_ros.tools.param_table --write docs/node.md"
    )
    assert ".venv/bin/python -m maptr_ros.tools.param_table --write docs/node.md" in text  # how to


def test_param_table_tool_writes_and_checks(tmp_path, capsys):
    page = tmp_path / "node.md"
    page.write_text(f"# x\n\n{param_table.BEGIN}\n| old |\n{param_table.END}\n\nafter\n")
    assert param_table.main(["--check", str(page)]) == 1
    assert "stale" in capsys.readouterr().out
    assert param_table.main(["--write", str(page)]) == 0
    assert param_table.main(["--check", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("# x\n\n") and text.endswith(f"{param_table.END}\n\nafter\n")
    assert "| `score_threshold.divider` | `0.3` | [0, 1] | live |" in text
    assert "| `tf_cache_s` | `10.0` | >= 0 | configure |" in text
    page.write_text("no markers\n")
    assert param_table.main(["--write", str(page)]) == 1
    assert "no single" in capsys.readouterr().err
    assert param_table.main(["--check", str(tmp_path / "none.md")]) == 1
