"""docs/commands.md is the command reference rendered from the argparse parsers; a stale file fails here."""

import argparse
import re
import subprocess
import sys

from conftest import ROOT


def test_docs_commands_md_is_what_the_parsers_give():
    from plir_twin.apps.cli.docs import DOCS_PATH, render

    assert (ROOT / DOCS_PATH).read_text() == render(), "docs/commands.md is out of date: run 'make docs-commands'"


def test_every_subcommand_and_every_option_is_in_the_reference():
    from plir_twin.apps.cli import build_parser
    from plir_twin.apps.cli.parser import subcommands

    text = (ROOT / "docs" / "commands.md").read_text()
    commands = subcommands(build_parser())
    assert [n for n, _ in commands][:3] == ["model info", "model export", "ik"] and len(commands) == 18
    headings = re.findall(r"^## plir (.+)$", text, re.M)
    assert headings == [n for n, _ in commands]
    for name, parser in commands:
        section = text.split(f"## plir {name}\n", 1)[1].split("\n## plir ", 1)[0]
        assert parser.description and parser.description.split(".")[0] in section
        for action in parser._actions:
            if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
                assert all(f"`{o}" not in section for o in action.option_strings), (name, action.option_strings)
                continue
            first = action.option_strings[0] if action.option_strings else (action.metavar or action.dest)
            assert f"`{first}" in section, (name, first)


def test_the_check_mode_fails_on_a_stale_file_and_passes_on_a_fresh_one(tmp_path):
    stale = tmp_path / "commands.md"
    stale.write_text((ROOT / "docs" / "commands.md").read_text().replace("--max-duration S", "--max-duration SECONDS", 1))
    run = lambda *a: subprocess.run([sys.executable, "-m", "plir_twin.apps.cli.docs", *a], capture_output=True, text=True, cwd=ROOT)  # noqa: E731
    proc = run("--check", "--out", str(stale))
    assert proc.returncode == 1 and proc.stderr.strip() == f"{stale} is out of date: run 'make docs-commands'"
    fresh = tmp_path / "fresh.md"
    assert run("--out", str(fresh)).returncode == 0
    assert run("--check", "--out", str(fresh)).returncode == 0
    assert fresh.read_text() == (ROOT / "docs" / "commands.md").read_text()


def test_the_readme_lists_every_command_once_with_a_link_into_the_reference():
    from plir_twin.apps.cli import build_parser
    from plir_twin.apps.cli.parser import subcommands

    readme = (ROOT / "README.md").read_text()
    table = readme.split("## Commands", 1)[1].split("\n## ", 1)[0]
    for name, _ in subcommands(build_parser()):
        anchor = f"(docs/commands.md#plir-{name.replace(' ', '-')})"
        assert table.count(anchor) == 1, name
    assert max(len(line) for line in table.splitlines()) < 200  # one short line per command
