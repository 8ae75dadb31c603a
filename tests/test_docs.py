"""The documentation: the site builds, every page is in its nav, every relative link resolves, the README's scenario
solves as the README says, and module docstrings stay short (their detail lives in docs/)."""

import ast
import json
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
