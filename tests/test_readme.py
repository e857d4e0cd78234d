"""README.md's snippets run as written.

Convention (stated at the top of the README's API section): the ```python blocks run in README order in one
namespace, so a block may use the names of earlier ones. A block whose info string is ``python slow``
compiles more than the planner the default run already compiles (AOT planner, warm starts, closed loop,
fits); it runs only with ``-m slow``, and no block of the default run may depend on it. ``python no-run``
marks a block that is not meant to run (there should be very few). The runner executes every block with
README.md as its file name and the README's line numbers, so a traceback points at the README line. TOML
blocks are loaded by the loader they document (parameters or a recording's frame). Bash blocks are not run.
"""

from __future__ import annotations

import tomllib

import pytest
from docblocks import ROOT, code_blocks, inline_code

from ttjax.data import load_frame
from ttjax.params import load_params

README = ROOT / "README.md"
FLAGS = {"slow", "no-run"}
MAX_NO_RUN = 2


def runnable(blocks, *, slow: bool):
    """The python blocks to execute: never ``no-run``; ``slow`` ones only if ``slow``."""
    return [b for b in blocks if b.lang == "python" and "no-run" not in b.flags and (slow or "slow" not in b.flags)]


def run_blocks(blocks, filename: str = "README.md") -> dict:
    """Execute blocks in order in one namespace; each compiled at its own line numbers of ``filename``."""
    namespace: dict = {"__name__": "__readme__"}
    for block in blocks:
        code = compile("\n" * (block.line - 1) + block.code, filename, "exec")
        exec(code, namespace)
    return namespace


@pytest.fixture(scope="module")
def blocks():
    return code_blocks(README.read_text())


def test_readme_python_blocks_run(blocks, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the snippets write my.toml, params.toml, …
    ns = run_blocks(runnable(blocks, slow=False))
    # What the strike-planning snippet states it computes.
    assert ns["q"].shape == (200, 7) and ns["check"].outcome.shape == ()
    assert (tmp_path / "my.toml").is_file()


@pytest.mark.slow
def test_readme_python_blocks_run_with_slow_ones(blocks, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns = run_blocks(runnable(blocks, slow=True))
    assert (tmp_path / "fp.npz").is_file() and (tmp_path / "params.toml").is_file()
    assert ns["result"].outcome.shape == (4,)


def test_readme_block_markers(blocks):
    python = [b for b in blocks if b.lang == "python"]
    assert len(python) >= 8
    for b in python:
        assert set(b.flags) <= FLAGS, f"README.md:{b.line}: unknown marker {b.flags} (known: {sorted(FLAGS)})"
    assert sum("no-run" in b.flags for b in python) <= MAX_NO_RUN
    fast = runnable(blocks, slow=False)
    assert fast and fast[0].code.startswith('import jax; jax.config.update("jax_enable_x64", True)')
    assert "tests/test_readme.py" in README.read_text()


def test_runner_selects_and_places_blocks(tmp_path):
    # A mutation of the block selection or of the line mapping fails here on a known text.
    text = (
        "# t\n\n```python\nx = 1\n```\n\n```bash\nexit 1\n```\n\n```python slow\ny = x + 1\n```\n\n"
        "```python no-run\nraise SystemExit\n```\n\n```python\nz = x * 10\n```\n\n```python\n\n1 / 0\n```\n"
    )
    blocks = code_blocks(text)
    assert [b.line for b in blocks if b.lang == "python"] == [4, 12, 16, 20, 24]
    fast, everything = runnable(blocks, slow=False), runnable(blocks, slow=True)
    assert [b.code for b in fast] == ["x = 1\n", "z = x * 10\n", "\n1 / 0\n"]
    assert [b.code for b in everything] == ["x = 1\n", "y = x + 1\n", "z = x * 10\n", "\n1 / 0\n"]
    ns = run_blocks(everything[:3])
    assert (ns["x"], ns["y"], ns["z"]) == (1, 2, 10)
    with pytest.raises(ZeroDivisionError) as err:
        run_blocks(fast)
    assert err.traceback[-1].lineno + 1 == 25  # the README's own line of `1 / 0` (pytest counts from 0)


def test_readme_toml_blocks_load(blocks, tmp_path):
    tomls = [b for b in blocks if b.lang == "toml"]
    assert len(tomls) >= 3
    for i, b in enumerate(tomls):
        path = tmp_path / f"block{i}.toml"
        path.write_text(b.code)
        data = tomllib.loads(b.code)
        if "units" in data:  # a recording's frame (ttjax.data.trials)
            load_frame(path)
        else:  # a parameters file
            assert set(data) <= {"ball", "table", "wam"}, f"README.md:{b.line}"
            p = load_params(path)
            for section, fields in data.items():
                for key, value in fields.items():
                    assert getattr(getattr(p, section), key) == value, f"README.md:{b.line}: {section}.{key}"


def cli_commands(text: str) -> list[list[str]]:
    """The words after ``ttjax`` of every ttjax command the README shows: in bash blocks (comments dropped)
    and in inline code spans that start with ``ttjax``."""
    lines = [ln.split("#")[0] for b in code_blocks(text, "bash") for ln in b.code.splitlines()]
    lines += [span for span in inline_code(text) if span.startswith("ttjax ")]
    commands = []
    for line in lines:
        for part in line.split("&&"):
            words = part.replace("[", " ").replace("]", " ").split()
            if "ttjax" in words:
                commands.append(words[words.index("ttjax") + 1 :])
    return commands


def check_cli(words: list[str], group) -> None:
    """Raise AssertionError unless ``words`` name existing (sub)commands and only their options."""
    cmd = group
    for w in words:
        if w.startswith("--"):
            known = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
            assert w.split("=")[0] in known, f"ttjax {' '.join(words)}: {w} is not an option of {cmd.name}"
        elif hasattr(cmd, "commands"):
            for name in w.split("|"):
                assert name in cmd.commands, f"ttjax {' '.join(words)}: {name} is not a command of {cmd.name}"
            cmd = cmd.commands[w.split("|")[0]]


def test_readme_cli_commands_exist():
    import typer

    from ttjax.cli import app, bench, fit, plan, render, sweep, tune  # noqa: F401  (the submodules register the commands)

    group = typer.main.get_command(app)
    commands = cli_commands(README.read_text())
    assert sum(w[:1] == ["plan"] for w in commands) >= 1 and sum(w[:1] == ["fit"] for w in commands) >= 3
    for words in commands:
        check_cli(words, group)
    with pytest.raises(AssertionError, match="--no-such-option"):
        check_cli(["plan", "--pos", "0,0,0", "--no-such-option"], group)
    with pytest.raises(AssertionError, match="nope"):
        check_cli(["bench", "ball|nope"], group)
