"""The Python examples of the README and of docs/ run as doctests: every example's output is what the code gives.

Each Markdown file's ```python code blocks are its doctest (one namespace per file, run from the repository root,
since the examples use its relative paths); everything outside those blocks is blanked, keeping the line numbers, so
a failure names the file and its line. A page's examples take a few seconds.
"""

import doctest

import pytest
from conftest import ROOT

PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]


def python_blocks(text: str) -> str:
    """The text of the ```python code blocks, every other line blank (so line numbers stay the file's)."""
    out, inside = [], False
    for line in text.splitlines():
        fence = line.strip()
        if not inside and fence.startswith("```python"):
            inside = True
            out.append("")
        elif inside and fence == "```":
            inside = False
            out.append("")
        else:
            out.append(line if inside else "")
    assert not inside, "a ```python block is not closed"
    return "\n".join(out) + "\n"


def _doctest(page: str) -> doctest.DocTest:
    body = python_blocks((ROOT / page).read_text(encoding="utf-8"))
    return doctest.DocTestParser().get_doctest(body, {}, page, str(ROOT / page), 0)


def test_the_block_extraction_keeps_line_numbers_and_only_python_blocks():
    text = "intro\n```python\n>>> 1 + 1\n2\n```\n```sh\n>>> not python\n```\n  ```python\n  >>> 3\n  3\n  ```\n"
    body = python_blocks(text).splitlines()
    assert len(body) == len(text.splitlines())
    assert body[2] == ">>> 1 + 1" and body[6] == "" and body[9] == "  >>> 3"
    examples = doctest.DocTestParser().get_examples("\n".join(body))
    assert [(e.source, e.want, e.lineno) for e in examples] == [("1 + 1\n", "2\n", 2), ("3\n", "3\n", 9)]


def test_the_examples_show_the_library_s_main_calls():
    """The README and the pages together keep showing what a user calls (the library page and the environment's)."""
    sources = " ".join(ex.source for page in PAGES for ex in _doctest(page).examples)
    for call in ("load(", "solve(", "simulate(", "simulate_batch(", "optimise(", "Params().replace(", "load_params(", "env.load(",
                 "env.run_episode("):
        assert call in sources, f"no doctested example shows {call}"
    assert len(_doctest("README.md").examples) >= 4 and len(_doctest("docs/library.md").examples) >= 15


@pytest.mark.parametrize("page", [p for p in PAGES if _doctest(p).examples])
def test_the_examples_run_as_doctests(page, monkeypatch):
    monkeypatch.chdir(ROOT)
    test = _doctest(page)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    lines = []
    runner.run(test, out=lines.append)
    result = runner.summarize(verbose=False)
    assert result.attempted == len(test.examples) and result.failed == 0, "".join(lines)
