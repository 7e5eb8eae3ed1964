"""The manuals say what the code does: every command, option, import and link in the README (and the
other user-facing pages) exists. A renamed option or a moved page fails here, not in a user's shell."""

import contextlib
import importlib
import io
import re
import runpy
import shlex
import sys
import warnings
from functools import cache
from pathlib import Path

from noodlesim.cli import main as noodlesim_main

import pytest

import learn  # noqa: F401  (torch before any MuJoCo EGL context)

ROOT = Path(__file__).resolve().parents[1]
MANUALS = [ROOT / "README.md", ROOT / "examples" / "README.md", ROOT / "docs" / "dataset_format.md"]
# every Markdown page a user reads (the fixtures' dataset cards are data, checked by test_card)
PAGES = sorted(
    p for p in ROOT.rglob("*.md") if not {".venv", "tests", ".git", "node_modules"} & set(p.relative_to(ROOT).parts)
)
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)
LAUNCHERS = {"python", ".venv/bin/python", "python3"}


def code_blocks(page: Path, *languages: str) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(page.read_text()) if m.group(1) in languages]


def command_lines(block: str) -> list[list[str]]:
    """The block's commands as words: continuation lines joined, comments and env assignments dropped,
    ``&&`` and ``;`` chains split."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        try:
            words = shlex.split(line, comments=True)
        except ValueError:  # an unbalanced quote in a comment's prose
            words = shlex.split(line.split("#")[0])
        command: list[str] = []
        for w in [*words, ";"]:
            if w in ("&&", ";", "||", "|"):
                while command and re.fullmatch(r"[A-Z_]+=.*", command[0]):
                    command.pop(0)
                if command:
                    out.append(command)
                command = []
            else:
                command.append(w)
    return out


def options_in(words: list[str]) -> list[str]:
    """The ``--options`` a command line names (``--a=b`` as ``--a``; ``[--x N]`` brackets dropped)."""
    found = []
    for w in words:
        for part in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", w):
            found.append(part)
    return found


@cache
def click_options(name: str) -> frozenset[str]:
    command = noodlesim_main.commands[name]
    opts = {"--help"}
    for p in command.params:
        opts.update(o for o in [*p.opts, *p.secondary_opts] if o.startswith("--"))
    return frozenset(opts)


@cache
def script_help(target: str, sub: str | None) -> str:
    """The ``--help`` text of a ``python -m module`` or ``python script.py`` entry point, run as
    ``__main__`` (as the shell would) with ``sys.argv`` set."""
    buf = io.StringIO()
    argv = [target, *([sub] if sub else []), "--help"]
    saved = sys.argv
    try:
        sys.argv = argv
        with (
            contextlib.redirect_stdout(buf),
            warnings.catch_warnings(),
            pytest.raises(SystemExit) as done,
        ):
            warnings.simplefilter("ignore", RuntimeWarning)  # runpy: the module is imported already
            if target.endswith(".py"):
                runpy.run_path(str(ROOT / target), run_name="__main__")
            else:
                runpy.run_module(target, run_name="__main__", alter_sys=True)
    finally:
        sys.argv = saved
    assert done.value.code in (0, None), f"{' '.join(argv)} exited with {done.value.code}"
    return buf.getvalue()


def check_command(words: list[str], where: str) -> list[str]:
    """Problems of one command line: an unknown noodlesim command or option, a missing script, an option
    that its script's --help does not list."""
    if words[0] in ("noodlesim", ".venv/bin/noodlesim"):
        if len(words) < 2 or words[1].startswith("-"):
            return []
        if words[1] not in noodlesim_main.commands:
            return [f"{where}: no command 'noodlesim {words[1]}'"]
        known = click_options(words[1])
        return [f"{where}: noodlesim {words[1]} has no {o}" for o in options_in(words[2:]) if o not in known]
    if words[0] == "bash" and len(words) > 1 and words[1].endswith(".sh"):
        return [] if (ROOT / words[1]).is_file() else [f"{where}: no script {words[1]}"]
    if words[0] not in LAUNCHERS or len(words) < 2:
        return []
    if words[1] == "-m" and len(words) > 2 and words[2].startswith("learn."):
        target, rest = words[2], words[3:]
        if target == "learn.train" and rest[:1] and not rest[0].startswith("-"):
            return check_help(target, rest[0], rest[1:], where)
        return check_help(target, None, rest, where)
    if words[1].endswith(".py") and words[1].split("/")[0] in ("experiments", "examples"):
        if not (ROOT / words[1]).is_file():
            return [f"{where}: no script {words[1]}"]
        return check_help(words[1], None, words[2:], where)
    return []


# entry points that pass the options they do not know on to another one
PASSED_ON = {"learn.ensemble": ("learn.train", "estimator")}
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def check_help(target: str, sub: str | None, rest: list[str], where: str) -> list[str]:
    text = script_help(target, sub) + (script_help(*PASSED_ON[target]) if target in PASSED_ON else "")
    listed = set(OPTION.findall(text))
    name = f"{target} {sub}" if sub else target
    return [f"{where}: {name} has no {o}" for o in options_in(rest) if o not in listed]


@pytest.mark.parametrize("page", MANUALS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_command_and_option_in_a_manual_exists(page):
    problems = []
    for i, block in enumerate(code_blocks(page, "bash", "sh", "")):
        for words in command_lines(block):
            problems += check_command(words, f"{page.name} block {i}: {' '.join(words)[:60]}")
    assert not problems, "\n".join(problems)


def test_every_option_the_readme_names_in_prose_belongs_to_some_command():
    """Options in the README's running text (`--x` in backticks) are options of noodlesim or of one of
    the scripts the README runs."""
    readme = ROOT / "README.md"
    text = readme.read_text()
    known = set().union(*(click_options(name) for name in noodlesim_main.commands))
    for module in sorted(set(re.findall(r"\blearn\.(?:train|evaluate|ensemble|calibrate|recrop|synthetic)\b", text))):
        for sub in (None, "autoencoder", "estimator") if module == "learn.train" else (None,):
            known |= set(OPTION.findall(script_help(module, sub)))
    for script in sorted(set(re.findall(r"\b(?:experiments|examples)/\w+\.(?:py|sh)\b", text))):
        if script.endswith(".sh"):  # a shell script's options are the ones its text handles
            known |= set(OPTION.findall((ROOT / script).read_text()))
        else:
            known |= set(OPTION.findall(script_help(script, None)))
    prose = FENCE.sub("", readme.read_text())
    named = {o for span in re.findall(r"`([^`]*)`", prose) for o in options_in([span])}
    assert len(named) >= 30 and len(known) >= 150  # the parsers found the options (a check of nothing passes)
    missing = sorted(named - known)
    assert not missing, f"options in the README's text that no command has: {missing}"


@pytest.mark.parametrize("page", MANUALS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_import_in_a_manuals_python_snippet_exists(page):
    problems = []
    for i, block in enumerate(code_blocks(page, "python")):
        try:
            compile(block, f"{page.name} block {i}", "exec")
        except SyntaxError as e:
            problems.append(f"{page.name} block {i}: {e}")
            continue
        for line in block.splitlines():
            m = re.match(r"\s*from ([\w.]+) import (.+?)(?:\s*#.*)?$", line)
            if m:
                module = importlib.import_module(m.group(1))
                for name in (n.strip().split(" as ")[0] for n in m.group(2).strip("()").split(",")):
                    if name and not hasattr(module, name):
                        try:
                            importlib.import_module(f"{m.group(1)}.{name}")
                        except ImportError:
                            problems.append(f"{page.name} block {i}: {m.group(1)} has no {name}")
            m = re.match(r"\s*import ([\w., ]+?)(?:\s*#.*)?$", line)
            if m:
                for name in (n.strip().split(" as ")[0] for n in m.group(1).split(",")):
                    importlib.import_module(name)
    assert not problems, "\n".join(problems)


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_every_relative_link_of_every_page_exists():
    problems = []
    link = re.compile(r"\]\(([^)\s]+)\)")
    for page in PAGES:
        text = FENCE.sub("", page.read_text())
        anchors = {slug(h) for h in re.findall(r"^#+ (.+)$", page.read_text(), re.M)}
        for target in link.findall(text):
            if re.match(r"[a-z]+:", target):  # https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                problems.append(f"{page.relative_to(ROOT)}: link to a missing {target}")
            elif anchor and dest == page and anchor not in anchors:
                problems.append(f"{page.relative_to(ROOT)}: no heading for #{anchor}")
            elif anchor and dest.suffix == ".md" and dest != page:
                theirs = {slug(h) for h in re.findall(r"^#+ (.+)$", dest.read_text(), re.M)}
                if anchor not in theirs:
                    problems.append(f"{page.relative_to(ROOT)}: {path} has no heading for #{anchor}")
    assert not problems, "\n".join(problems)


def test_the_checks_see_what_they_check():
    """The parsers above find what the README holds (a check that matched nothing would pass)."""
    readme = ROOT / "README.md"
    lines = [w for b in code_blocks(readme, "bash", "sh", "") for w in command_lines(b)]
    assert sum(w[0] in ("noodlesim", ".venv/bin/noodlesim") for w in lines) >= 20
    assert any(w[:3] == ["python", "-m", "learn.train"] for w in lines)
    assert check_command(["noodlesim", "bench", "--no-such-option"], "x") == [
        "x: noodlesim bench has no --no-such-option"
    ]
    assert check_command(["noodlesim", "frobnicate"], "x") == ["x: no command 'noodlesim frobnicate'"]
    assert check_command(["python", "experiments/no_such_script.py"], "x") == [
        "x: no script experiments/no_such_script.py"
    ]
    assert check_command(["python", "-m", "learn.train", "estimator", "--no-such-option"], "x")
    assert not check_command(["python", "-m", "learn.train", "estimator", "--end-to-end"], "x")
    assert len(code_blocks(readme, "python")) >= 5 and len(PAGES) >= 25
    assert slug("Closed-loop benchmark") == "closed-loop-benchmark" and slug("Gymnasium and dm_control") == (
        "gymnasium-and-dm_control"
    )
