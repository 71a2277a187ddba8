"""Every ``wmr-cosim`` command that README.md, docs/*.md and the ``--help`` examples show is one the
CLI takes as written (issue 25): its command, options and choices parse, and the files it names
under systems/ and studies/ exist. A slow test runs docs/master.md's and docs/ssp.md's blocks as
written, from a folder laid out like a checkout, so a changed page cannot drift from what works."""
from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_OPERATORS = {"|", "||", "&&", ";", "&"}
#: Placeholders the pages use for what the reader supplies, and a value of that kind.
PLACEHOLDERS = {"COMMAND": "run", "STUDY.toml": "studies/disturbance_sweep.toml", "tcp://HOST:8786": "tcp://127.0.0.1:8786"}


def _blocks(text: str):
    """The shell blocks (```bash, ```sh) of a Markdown text, with their first line number."""
    for m in re.finditer(r"^```(bash|sh)\n(.*?)^```", text, re.S | re.M):
        yield text.count("\n", 0, m.start()) + 2, m.group(2)


def _logical_lines(block: str, first: int):
    """(line number, line) of a block, continuation lines joined."""
    number, pending = first, ""
    for i, line in enumerate(block.splitlines()):
        if not pending:
            number = first + i
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        yield number, pending + line
        pending = ""


def _wmr_commands(line: str):
    """The argument lists of the ``wmr-cosim`` commands on a shell line (comments and
    redirections dropped, split at ``|``, ``&&``, ``;`` and ``&``)."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    tokens, argv = list(lexer), None
    for token in [*tokens, ";"]:
        if token in SHELL_OPERATORS or token.startswith((">", "<", "2>")):
            if argv is not None:
                yield argv
            argv = None
        elif argv is not None:
            argv.append(token)
        elif token.endswith("wmr-cosim"):
            argv = []


def documented_commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every wmr-cosim command in the pages' shell blocks and the --help examples."""
    found = []
    for page in PAGES:
        for first, block in _blocks(page.read_text(encoding="utf-8")):
            for number, line in _logical_lines(block, first):
                for argv in _wmr_commands(line):
                    found.append((f"{page.relative_to(ROOT)}:{number}", argv))
    from wmr_cosim.cli.app import _parser

    parser = _parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in [("", parser), *sub.choices.items()]:
        for line in (p.epilog or "").splitlines():
            for argv in _wmr_commands(line.strip()):
                found.append((f"wmr-cosim {name} --help".replace("  ", " "), argv))
    return found


COMMANDS = documented_commands()


def test_the_pages_show_the_commands_users_come_for():
    shown = {argv[0] for _, argv in COMMANDS if argv and not argv[0].startswith("-")}
    assert len(COMMANDS) >= 40
    assert {"build", "validate", "run", "plot", "export-ssp", "import-ssp", "sweep", "emulate-hardware",
            "check-hardware", "examples", "paper", "host-env"} <= shown, shown


def _parse(argv: list[str]) -> tuple[int, str]:
    """Exit status of argparse on ``argv`` (0: parsed) and what it printed."""
    from wmr_cosim.cli.app import _parser

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            _parser().parse_args(argv)
        except SystemExit as e:
            return int(e.code or 0), err.getvalue()
    return 0, ""


@pytest.mark.parametrize("where, argv", COMMANDS, ids=[f"{w}:{' '.join(a)[:40]}" for w, a in COMMANDS])
def test_a_documented_command_parses_as_written(where, argv):
    argv = [PLACEHOLDERS.get(a, a) for a in argv]
    if any(a.startswith("[") for a in argv):
        # A synopsis (`--key-file F] [--mode lockstep|realtime|both]`): its options must exist.
        _options_exist(where, argv)
        return
    status, err = _parse(argv)
    assert status == 0, f"{where}: `wmr-cosim {shlex.join(argv)}` is refused: {err.strip()}"
    for a in argv:
        for path in re.findall(r"(?:^|/)((?:systems|studies)/[\w.-]+\.toml)$", a):
            assert (ROOT / path).is_file(), f"{where}: {a} names {path}, which is not shipped"


def _options_exist(where: str, argv: list[str]) -> None:
    from wmr_cosim.cli.app import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command")
    command = sub.choices[argv[0]]
    known = {s for action in command._actions for s in action.option_strings}
    for token in argv[1:]:
        option = token.strip("[]").split("=")[0]
        if option.startswith("--"):
            assert option in known, f"{where}: the synopsis of {argv[0]} shows {option}, which it lacks"


def test_a_wrong_option_in_a_page_would_be_caught():
    assert _parse(["run", "systems/iafc_circle.toml", "--stop-at", "2"])[0] == 2
    assert list(_wmr_commands(".venv/bin/wmr-cosim a b # c && d")) == [["a", "b"]]
    assert list(_wmr_commands("x && wmr-cosim a > f.txt & wmr-cosim b | tail")) == [["a"], ["b"]]


def _block_after(page: str, marker: str) -> str:
    """The first shell block of docs/``page`` after the line containing ``marker``, as written."""
    text = (ROOT / "docs" / page).read_text(encoding="utf-8")
    tail = text[text.index(marker):]
    return next(_blocks(tail))[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_the_master_and_ssp_pages_work_as_written(tmp_path):
    """docs/master.md's commands, its HIL block and docs/ssp.md's import block, each exactly as
    written, in one bash script from a folder laid out like a checkout (``wmr-cosim examples``
    and ``.venv`` the project's). Two substitutions, both for what the reader supplies: the SSP
    archive ``model.ssp`` is the one master.md exported, and the emulator's port 47600 one the
    OS has free (tests use no fixed port), in the emulator's command and the HIL system file alike."""
    work = tmp_path / "checkout"
    made = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "examples", str(work)],
                          capture_output=True, text=True, timeout=600)
    assert made.returncode == 0, made.stderr
    (work / ".venv").symlink_to(Path(sys.prefix))
    port = str(_free_port())
    hil_system = work / "systems" / "iafc_circle_hil.toml"
    assert "port = 47600" in hil_system.read_text()
    hil_system.write_text(hil_system.read_text().replace("port = 47600", f"port = {port}"))
    blocks = [_block_after("master.md", "## Commands, exit status and errors"),
              _block_after("master.md", "Try it against the emulator").replace("47600", port),
              "cp iafc.ssp model.ssp\n" + _block_after("ssp.md", "import-ssp")]
    # A failed command must not leave the emulator holding the script's output open.
    script = "set -euo pipefail\ntrap 'kill $(jobs -p) 2>/dev/null || true' EXIT\n" + "\n".join(blocks)
    env = {k: v for k, v in os.environ.items() if not k.startswith("WMR_COSIM")}
    proc = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True,
                          timeout=900, env=env)
    assert proc.returncode == 0, f"exit {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    assert (work / "results" / "run.csv").stat().st_size > 1_000_000        # 20 s at 1 kHz
    assert any((work / "results").glob("*.png")) and (work / "iafc.ssp").is_file()
    assert (work / "results" / "hil.json").is_file()
    assert (work / "imported" / "model.toml").is_file()


def _headings(path: Path) -> list[str]:
    return [line.lstrip("#").strip().lower() for line in path.read_text(encoding="utf-8").splitlines()
            if line.startswith("#")]


REFERENCE = re.compile(r'(docs/[a-z_0-9]+\.md|README)(?:[:,] "([^"]+)"|[:,] ([A-Z][^)";`]*))')


def test_every_page_and_section_that_messages_and_pages_point_to_exists():
    """``(docs/sweeps.md: Running on a cluster)``, ``docs/fmus.md, "FMUs and their interface"``,
    ``(README, Layout)``: the page exists and has a heading containing the section's name (messages
    pointed to README sections that had moved to docs/ pages)."""
    sources = [*PAGES, *sorted((ROOT / "wmr_cosim").rglob("*.py"))]
    checked = 0
    for source in sources:
        text = source.read_text(encoding="utf-8")
        for m in REFERENCE.finditer(text):
            page = ROOT / ("README.md" if m.group(1) == "README" else m.group(1))
            where = f"{source.relative_to(ROOT)}: {m.group(0)!r}"
            assert page.is_file(), f"{where} names a page that does not exist"
            section = " ".join((m.group(2) or m.group(3)).split()).rstrip(".").lower()
            assert any(section in h for h in _headings(page)), f"{where}: {page.name} has no such section"
            checked += 1
    assert checked >= 10
