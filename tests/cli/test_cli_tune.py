"""Bad options of `ttjax tune`: one line naming the option, exit code 2, before anything compiles."""

import pytest
from typer.testing import CliRunner

from ttjax.cli import app, register_commands

register_commands()


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["tune", "--gun", "middle"], "--gun"),
        (["tune", "--goal", "1,2,3"], "--goal"),
        (["tune", "--goal", "0,nan"], "--goal"),
        (["tune", "--steps", "0"], "--steps"),
        (["tune", "--batch", "0"], "--batch"),
        (["tune", "--lr", "0"], "--lr"),
        (["tune", "--t-land", "0.01"], "--t-land"),
        (["tune", "--noise-pos", "-1"], "--noise-pos"),
        (["tune", "--eval", "-1"], "--eval"),
    ],
)
def test_bad_option_is_one_line_naming_it(argv, option):
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and option in lines[0], result.output
