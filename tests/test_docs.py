"""The documentation keeps working: the README's walkthrough runs and prints what it shows, every shell
example in the README and docs/ names a real command and real options, the README's links reach files,
and the MkDocs site builds with warnings as errors.  (The Python examples of README.md and docs/*.md run
as doctests: --doctest-glob in pyproject.toml.)"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").rglob("*.md"))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _blocks(text: str, lang: str) -> list[str]:
    """The fenced blocks of one language, in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def _section(text: str, title: str) -> str:
    start = text.index(f"\n## {title}")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _shell_lines(text: str) -> list[str]:
    """Every shell command shown: `$ ...` lines of console blocks and indented command lines."""
    lines = []
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("$ "):
            lines.append(stripped[2:])
        elif line.startswith("    ") and stripped.startswith(("symcal ", "pip install", "jupyter ")):
            lines.append(stripped)
    return lines


def test_readme_walkthrough_runs_and_prints_what_it_shows(tmp_path):
    """Every command of the README's walkthrough, run in a fresh directory beside a copy of examples/:
    it succeeds, and every output line the README shows is a line the command printed."""
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    walk = _section((ROOT / "README.md").read_text(encoding="utf-8"), "Walkthrough")
    for script in _blocks(walk, "python"):
        name = script.splitlines()[0].lstrip("# ").strip()
        assert name.endswith(".py"), script
        (tmp_path / name).write_text(script, encoding="utf-8")
    commands = 0
    for block in _blocks(walk, "console"):
        steps: list[tuple[str, list[str]]] = []
        for line in block.splitlines():
            if line.startswith("$ "):
                steps.append((line[2:], []))
            elif line.strip():
                steps[-1][1].append(line.strip())
        for command, shown in steps:
            argv = shlex.split(command.split("  #")[0])
            assert argv[0] in ("symcal", "python"), command
            argv = [sys.executable, "-m", "symcal", *argv[1:]] if argv[0] == "symcal" else [sys.executable, *argv[1:]]
            p = subprocess.run(argv, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
            assert p.returncode == 0, (command, p.stderr)
            printed = {line.strip() for line in (p.stdout + p.stderr).splitlines()}
            for line in shown:
                assert line in printed, (command, line)
            commands += 1
    assert commands >= 5  # analyze, simulate, calibrate (with its report), emit, compensate
    assert (tmp_path / "report.html").stat().st_size > 0


def _help(command: str) -> str:
    p = subprocess.run([sys.executable, "-m", "symcal", command, "--help"], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (command, p.stderr)
    return p.stdout


def test_shell_examples_name_real_commands_and_options():
    """A `symcal CMD --option` shown in the README or in docs/ is an option that `symcal CMD --help` lists
    (the docs cannot drift from the CLI), and an unquoted 3-UPS&UP never appears (it would background)."""
    helps: dict[str, str] = {}
    seen = 0
    for page in [ROOT / "README.md", *PAGES]:
        for line in _shell_lines(page.read_text(encoding="utf-8")):
            assert not re.search(r"(?<!')3-UPS&UP(?!')", line), (page.name, line)
            words = shlex.split(line.split("  #")[0])
            if words[0] != "symcal" or len(words) < 2 or words[1].startswith("-"):
                continue
            command = words[1]
            assert command in ("analyze", "table", "emit", "calibrate", "simulate", "list"), (page.name, line)
            if command not in helps:
                helps[command] = _help(command)
            for word in words[2:]:
                option = word.split("=")[0]
                if option.startswith("--"):
                    assert re.search(rf"(^|[\s\[,]){re.escape(option)}\b", helps[command]), (page.name, line, option)
            seen += 1
    assert seen >= 30


def test_readme_is_a_front_page_whose_links_reach_files():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert links
    for link in links:
        if "://" not in link:
            assert (ROOT / link).exists(), link
    for page in PAGES:  # every docs page is reachable from the README's documentation section or the docs home
        rel = page.relative_to(ROOT).as_posix()
        assert rel in text or page.name == "index.md", rel


def test_docs_build_strict(tmp_path):
    """mkdocs build --strict: a broken link, a missing anchor or a page missing from the nav fails."""
    pytest.importorskip("mkdocs")
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f", str(ROOT / "mkdocs.yml"),
                        "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "site" / "index.html").exists()
