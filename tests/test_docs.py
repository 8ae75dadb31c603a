"""The documentation: the site builds, every page is in its nav, every relative link resolves, the README's scenario
solves as the README says, and module docstrings stay short (their detail lives in docs/)."""

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, run_plir

DOCS = ROOT / "docs"
PAGES = sorted(p.name for p in DOCS.glob("*.md"))
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
MAX_DOCSTRING = 1500


def _slug(heading: str) -> str:
    """A heading's anchor as mkdocs (toc) and GitHub make it: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return re.sub(r"\s", "-", text)


def _anchors(path: Path) -> set[str]:
    text, inside, out = path.read_text(encoding="utf-8"), False, set()
    for line in text.splitlines():
        if line.startswith("```"):
            inside = not inside
        elif not inside and (m := re.match(r"#{1,6} (.+)", line)):
            out.add(_slug(m.group(1)))
    return out


def _links(path: Path) -> list[tuple[int, str]]:
    """(line, target) of every Markdown link outside code blocks."""
    inside, out = False, []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.lstrip().startswith("```"):
            inside = not inside
        elif not inside:
            out.extend((n, m.group(1)) for m in LINK.finditer(line))
    return out


def test_the_slug_rule_matches_the_headings_linked():
    assert _slug("The Twin (`model/twin.py`)") == "the-twin-modeltwinpy"
    assert _slug("plir model info") == "plir-model-info" and _slug("Lab logs") == "lab-logs"


def test_every_page_is_in_the_nav_once_and_the_nav_names_no_missing_page():
    nav = re.findall(r"^\s+- [^:]+: (\S+\.md)$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert sorted(nav) == PAGES and len(nav) == len(set(nav))
    assert nav[0] == "index.md"


@pytest.mark.parametrize("page", ["README.md", *(f"docs/{p}" for p in PAGES)])
def test_every_relative_link_resolves_to_a_file_and_its_heading(page):
    path = ROOT / page
    bad = []
    for line, target in _links(path):
        if re.match(r"[a-z]+:", target):
            continue  # http(s), mailto: not checked here
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.is_file():
            bad.append(f"{page}:{line}: {target} (no such file)")
        elif page.startswith("docs/") and DOCS not in dest.parents:
            bad.append(f"{page}:{line}: {target} (outside docs/: the site cannot serve it; write it as code)")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(f"{page}:{line}: {target} (no heading #{anchor})")
    assert bad == []


def test_the_readme_links_every_docs_page():
    linked = {t.split("#")[0] for _, t in _links(ROOT / "README.md") if t.startswith("docs/")}
    assert sorted(Path(t).name for t in linked) == PAGES


def test_the_site_builds_strictly(tmp_path):
    """mkdocs build --strict (a few seconds): a broken link, a missing anchor or a page outside the nav fails it."""
    exe = Path(sys.executable).with_name("mkdocs")
    proc = subprocess.run([str(exe), "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                          capture_output=True, text=True, env={"NO_MKDOCS_2_WARNING": "1", "PATH": str(exe.parent)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    built = {p.parent.name for p in (tmp_path / "site").glob("*/index.html")}
    assert built == {p[:-3] for p in PAGES if p != "index.md"} and (tmp_path / "site" / "index.html").is_file()


#: A subsystem's page, as issue 30 lists them (the command reference has its own: docs/commands.md).
SUBSYSTEM_PAGES = {"model": "model.md", "trajectories": "trajectories.md", "closed loop": "closed-loop.md", "planning": "planning.md",
                   "optimisation": "optimisation.md", "ensembles": "ensembles.md", "library": "library.md",
                   "identification": "identification.md", "environment": "environment.md"}


def test_a_page_per_subsystem_each_in_the_nav_and_linked_from_the_readme():
    nav = (ROOT / "mkdocs.yml").read_text()
    linked = {Path(t.split("#")[0]).name for _, t in _links(ROOT / "README.md") if t.startswith("docs/")}
    for subsystem, page in SUBSYSTEM_PAGES.items():
        text = (DOCS / page).read_text(encoding="utf-8")
        assert text.startswith("# ") and len(text.split()) > 300, subsystem  # a page with a title and content
        assert f": {page}" in nav and page in linked, subsystem


def _paragraphs(text: str) -> list[str]:
    """The prose paragraphs of a Markdown text (a list item is one), outside code blocks, tables and headings."""
    out, cur, inside = [], [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            inside = not inside
            continue
        if inside:
            continue
        if not line.strip() or line.startswith(("#", "|")) or (line.lstrip().startswith("- ") and cur):
            out.extend([" ".join(cur)] if cur else [])
            cur = []
        if line.strip() and not line.startswith(("#", "|")):
            cur.append(line.strip())
    return out + ([" ".join(cur)] if cur else [])


def test_the_readme_is_a_short_guide():
    """Issue 30 found a 338-line, 4,619-word README with table cells of about 1,500 characters and a 400-word paragraph
    on `make demo`; the reference is in docs/ now. Quick start is two commands with their times, idle and loaded."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    cells = [c.strip() for line in text.splitlines() if line.startswith("|") for c in line.strip("|").split("|")]
    assert len(text.split()) < 3200 and max(len(c) for c in cells) <= 200
    assert max(len(p.split()) for p in _paragraphs(text)) <= 120
    quick = _section("Quick start")
    assert re.findall(r"^make (\w+)", _block(quick, "sh"), re.M) == ["demo", "test"]
    head = next(line for line in quick.splitlines() if line.startswith("| |"))
    assert "idle" in head and "loaded" in head
    rows = [line.strip("|").split("|") for line in quick.splitlines() if line.startswith("| ") and line != head and "---" not in line]
    assert [r[0].strip().split(" (")[0] for r in rows] == ["install", "`make demo`", "`make test`"]
    assert all(re.search(r"\d+ (s|min)", cell) for r in rows for cell in r[1:3])  # a time, idle and loaded, for each
    assert "make test-fast" in quick and "make docs" in quick


def _dry_run(target: str) -> str:
    """The pytest line ``make -n TARGET`` would run (also under a make, whose MAKEFLAGS print directories).

    The install stamp is a path that is no makefile: make runs the recipes that remake a makefile even under ``-n``, so
    ``STAMP=Makefile`` made this dry run create a venv and pip install whenever pyproject.toml was the newer file."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MAKE", "MFLAGS"))}
    proc = subprocess.run(["make", "--no-print-directory", "-n", target, "BIN=.venv/bin", "STAMP=.dry-run-install-stamp"], cwd=ROOT,
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    return next(line for line in reversed(proc.stdout.splitlines()) if "pytest" in line)


def test_make_test_prints_each_test_s_name_and_test_fast_lists_real_modules():
    """`make test` prints progress a person can read (pytest -v: every test's name and result, the slowest at the end);
    `make test-fast` names only test modules that exist, and leaves out the slow ones (docs/development.md)."""
    test = _dry_run("test")
    assert "pytest" in test and re.search(r"(^| )-v( |$)", test) and "--durations=" in test
    fast = _dry_run("test-fast")
    modules = re.findall(r"tests/(test_\w+)\.py", fast)
    assert len(modules) >= 10 and all((ROOT / "tests" / f"{m}.py").is_file() for m in modules)
    assert not {"test_render", "test_simulate", "test_optimise", "test_cli", "test_stability"} & set(modules)


def _docstrings():
    for f in sorted((ROOT / "plir_twin").rglob("*.py")):
        doc = ast.get_docstring(ast.parse(f.read_text(encoding="utf-8")), clean=False)
        yield f.relative_to(ROOT), doc or ""


def test_no_module_docstring_is_over_1500_characters():
    long = [f"{f}: {len(d)} characters" for f, d in _docstrings() if len(d) > MAX_DOCSTRING]
    assert long == [], "a module docstring says what the module is, its units and sections, and links its docs page"


def test_every_docs_page_a_docstring_names_exists_with_its_heading():
    named = 0
    for f, doc in _docstrings():
        for page, anchor in re.findall(r"docs/([a-z\-]+\.md)(?:#([a-z0-9_\-]+))?", doc):
            named += 1
            assert page in PAGES, f"{f} names docs/{page}"
            assert not anchor or anchor in _anchors(DOCS / page), f"{f} names docs/{page}#{anchor}"
    assert named >= 20


# ------------------------------------------------------------------ the README's common tasks
def _section(name: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text.split(f"\n## {name}\n", 1)[1].split("\n## ", 1)[0]


def _block(text: str, lang: str) -> str:
    m = re.search(rf"^\s*```{lang}\n(.*?)^\s*```$", text, re.S | re.M)
    assert m, f"no ```{lang} block"
    return "\n".join(line.strip() if lang == "console" else line for line in m.group(1).splitlines())


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    path = tmp_path_factory.mktemp("readme") / "box.toml"
    path.write_text(_block(_section("Common tasks"), "toml"))
    return path


def test_the_readme_scenario_loads_with_the_keys_it_shows(box):
    from plir_twin.scenario import load

    sc = load(box)
    assert sc.name == "Round a box" and sc.gripper == "front" and sc.waypoints.shape == (3, 3)
    assert [(b.name, b.lo, b.hi) for b in sc.obstacles] == [("damper", (-0.10, -0.12, 0.30), (0.02, -0.06, 0.45))]
    assert sc.avoidance.clearance == 0.02 and sc.avoidance.mode == "off"


def test_plir_solve_prints_what_the_readme_shows(box):
    shown = _block(_section("Common tasks"), "console").splitlines()
    assert shown[0] == "$ .venv/bin/plir solve box.toml"
    rc, out, err = run_plir("solve", box, cwd=box.parent)
    assert rc == 0, err
    printed = [line.strip() for line in out.splitlines()]
    for line in shown[1:]:
        head = line.removesuffix("...").rstrip()
        assert any(p.startswith(head) for p in printed), f"the README shows {line!r}; plir solve printed:\n{out}"


def test_the_readme_s_closed_loop_and_ito_numbers_are_the_commands(box):
    tasks = _section("Common tasks")
    rc, out, err = run_plir("simulate", box, "--json", cwd=box.parent)
    assert rc == 0, err
    sim = json.loads(out)
    assert f"{sim['charge_C']:.3f} C here against the ID model's {sim['id_charge_C']:.3f} C" in tasks
    ratio = sim["limit_ratio"]
    assert ratio["speed"] > 1 and ratio["current"] > 1 and ratio["torque"] < 1
    assert f"speed {ratio['speed']:.3f} and current {ratio['current']:.3f}: broken" in tasks
    rc, out, err = run_plir("optimise", box, "--method", "ito", "--model", "id", "--json", cwd=box.parent)
    assert rc == 0, err
    ito = json.loads(out)
    times = ", ".join(f"{r:.3f}" for r in ito["interval_times_s"])
    assert ito["optimiser"]["success"] is True
    assert f"({times} s, {ito['charge_C']:.3f} C: {100 * ito['optimiser']['charge_reduction']:.1f}% less than equal intervals" in tasks


def test_the_scenario_page_s_example_of_every_key_loads():
    import tomllib

    from plir_twin.scenario import parse

    text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    sc = parse(tomllib.loads(_block(text.split("## Every key", 1)[1], "toml")), "docs/scenarios.md")
    assert sc.interval_times == (1.2, 0.7) and sc.degree == 5 and sc.jumper.radius == 0.0125
    assert sc.obstacles[0].name == "suspension clamp" and sc.avoidance.inflation == (0.11, 0.03, 0.05)
