"""The README's Python API section runs as doctests: every example's output is what the code gives.

The section is parsed from README.md between "## Python API" and the next "## " heading; the Markdown code fences
are blanked (a fence line right after an output would otherwise be read as part of it). It runs from the repository
root (the examples use its relative paths) in a few seconds.
"""

import doctest
import re

from conftest import ROOT

SECTION = re.compile(r"^## Python API\n(.*?)(?=^## )", re.S | re.M)


def _section() -> tuple[str, int]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = SECTION.search(text)
    assert m, "README.md has no '## Python API' section"
    body = "\n".join("" if line.startswith("```") else line for line in m.group(1).splitlines())
    return body, text[: m.start(1)].count("\n")


def test_the_python_api_section_runs_as_doctests(monkeypatch):
    body, line = _section()
    monkeypatch.chdir(ROOT)
    test = doctest.DocTestParser().get_doctest(body, {}, "README.md: Python API", str(ROOT / "README.md"), line)
    kinds = " ".join(ex.source for ex in test.examples)
    for call in ("load(", "solve(", "simulate(", "simulate_batch(", "optimise(", "Params().replace(", "load_params(", "env.load(",
                 "env.run_episode("):
        assert call in kinds, f"the Python API section no longer shows {call}"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    lines = []
    runner.run(test, out=lines.append)
    result = runner.summarize(verbose=False)
    assert result.attempted >= 25 and result.failed == 0, "".join(lines)
