"""Errors under a command speak its command line: flags where the library names keywords."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.cli.app import KEYWORD_ALIASES, command_line_flags
from swarmguard.cli.messages import CommandFlag, command_line_message
from swarmguard.data import DatasetWriter, example_tables
from swarmguard.errors import ConfigurationError, DatasetError, InputError, KeywordFix

runner = CliRunner()
PACKAGE = Path(__file__).resolve().parents[2] / "src" / "swarmguard"
#: Python's way of setting a keyword, which a command line cannot type.
KEYWORD_SETTING = re.compile(r"\b[a-z_]+=(?:True|False|None)\b")
FLAGS = {
    "fpr": CommandFlag("--fpr"),
    "overwrite": CommandFlag("--overwrite", is_flag=True),
    "countermeasure": CommandFlag("--countermeasure", "--no-countermeasure", is_flag=True),
    "learning_rate": CommandFlag("--lr"),
    "src": CommandFlag("SRC"),
}


@pytest.mark.parametrize(
    ("error", "said"),
    [
        (InputError("fpr: expected a probability"), "--fpr: expected a probability"),
        (InputError("learning_rate: expected > 0"), "--lr: expected > 0"),
        (InputError("fpr and learning_rate: too big"), "--fpr and --lr: too big"),
        (InputError("seed: expected >= 0"), "seed: expected >= 0"),  # no such flag: as it is
        (InputError("runs table, column 'x': bad"), "runs table, column 'x': bad"),
        (InputError("src: not a folder"), "SRC: not a folder"),
        (InputError("the fpr: is not a subject"), "the fpr: is not a subject"),
        (
            DatasetError("d holds another dataset", fix=KeywordFix("overwrite", True, "to go")),
            "d holds another dataset, or pass --overwrite to go",
        ),
        (
            DatasetError("d is incomplete", fix=KeywordFix("allow_incomplete", True, "to read")),
            "d is incomplete",
        ),
        (
            InputError("x", fix=KeywordFix("countermeasure", False, "to let them be")),
            "x, or pass --no-countermeasure to let them be",
        ),
        (InputError("x", fix=KeywordFix("overwrite", None, "to skip")), "x"),
    ],
)
def test_messages_name_the_flags(error: InputError, said: str) -> None:
    assert command_line_message(error, FLAGS) == said


def test_the_library_still_names_its_keywords() -> None:
    error = DatasetError("d is incomplete", fix=KeywordFix("allow_incomplete", True, "to read"))
    assert str(error) == "d is incomplete, or pass allow_incomplete=True to read"


def test_every_command_reports_through_its_own_flags() -> None:
    commands = typer.main.get_command(app).commands
    assert set(KEYWORD_ALIASES) <= set(commands)
    for name, command in commands.items():
        flags = command_line_flags(name)  # an alias naming no parameter raises here
        for keyword, parameter in KEYWORD_ALIASES.get(name, {}).items():
            assert flags[keyword] == flags[parameter]
        assert f"_exit_on_error({name!r})".replace("'", '"') in inspect.getsource(
            command.callback
        ), name


def _strings_raised(source: str) -> list[tuple[int, str]]:
    """The literal text of every ``raise`` statement's message, with its line."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Raise) and node.exc is not None:
            for part in ast.walk(node.exc):
                if isinstance(part, ast.Constant) and isinstance(part.value, str):
                    found.append((node.lineno, part.value))
    return found


def test_no_library_message_spells_a_keyword_setting() -> None:
    """``pass overwrite=True`` goes through KeywordFix, which each command says its own way."""
    spelled = [
        f"{path.relative_to(PACKAGE)}:{line}: {text}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line, text in _strings_raised(path.read_text())
        if KEYWORD_SETTING.search(text)
    ]
    assert not spelled, "\n".join(spelled)


def test_the_check_finds_a_spelled_setting() -> None:
    source = 'raise DatasetError(f"{folder} is old; pass overwrite=True")\n'
    assert [bool(KEYWORD_SETTING.search(text)) for _, text in _strings_raised(source)] == [True]


def test_a_dataset_of_another_job_names_overwrite(tmp_path: Path) -> None:
    DatasetWriter(tmp_path / "d", {"command": "someone else's"})
    result = runner.invoke(app, ["simulate", "--runs", "2", "--out", str(tmp_path / "d")])
    assert result.exit_code == 2
    assert "or pass --overwrite to replace it" in result.output
    assert not KEYWORD_SETTING.search(result.output)


def test_an_unfinished_dataset_offers_no_keyword(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path / "d", {"command": "x"}, expected_shards=2)
    writer.write_shard(0, example_tables(n_runs=2))
    result = runner.invoke(
        app, ["evaluate", "--detector", "default", "--data", str(tmp_path / "d"),
              "--out", str(tmp_path / "out")],
    )  # fmt: skip
    assert result.exit_code == 2 and "is incomplete (1 of 2 shards)" in result.output
    assert "rerun the command that wrote it" in result.output
    assert "allow_incomplete" not in result.output and not KEYWORD_SETTING.search(result.output)


#: DATA and OUT stand for a finished dataset of two runs and a new folder.
@pytest.mark.parametrize(
    ("arguments", "said"),
    [
        (["train", "--data", "DATA", "--out", "OUT", "--model", "lloyd", "--lr", "0"],
         "--lr: expected a finite value > 0"),
        (["train", "--data", "DATA", "--out", "OUT", "--model", "lloyd", "--schedule", "x"],
         "--schedule: expected one of"),
        (["simulate", "--out", "OUT", "--runs", "2", "--antagonists", "teleport"],
         "--antagonists: unknown 'teleport'"),
        (["simulate", "--out", "OUT", "--runs", "2", "--preset", "moon"],
         "--preset: unknown 'moon'"),
        (["simulate", "--out", "OUT", "--runs", "2", "--address", "h:1"],
         "--address: only with backend 'ray'"),
        (["calibrate", "--model", "default", "--data", "DATA", "--out", "OUT", "--fpr", "2"],
         "--fpr: expected a probability"),
        (["calibrate", "--model", "default", "--data", "DATA", "--out", "OUT", "--criterion",
          "x"], "--criterion: expected one of"),
        (["calibrate", "--model", "no-such", "--data", "DATA", "--out", "OUT"],
         "--model: 'no-such' is no file and not a shipped detector"),
        (["evaluate", "--detector", "no-such", "--data", "DATA", "--out", "OUT"],
         "--detector: 'no-such' is no file"),
        (["evaluate", "--detector", "wide", "--data", "DATA", "--out", "OUT"],
         "'wide' is now called 'default'"),
        (["calibrate", "--model", "wide", "--data", "DATA", "--out", "OUT"],
         "'wide' is now called 'default'"),
        (["evaluate", "--detector", "default", "--data", "DATA", "--out", "OUT", "--runs", "7"],
         "--runs: [7] are not runs of"),
        (["search", "--data", "DATA", "--model", "lloyd", "--study", "OUT", "--trials", "1",
          "--objective", "auroc"], "--validation-data: the auroc objective needs"),
        (["ablation", "--data", "DATA", "--out", "OUT", "--ablations", "x"],
         "--ablations: unknown ['x']"),
        (["lab-sim", "--lcm", "memq://", "--antagonist", "teleport"],
         "--antagonist: unknown 'teleport'"),
    ],
)  # fmt: skip
def test_library_refusals_name_the_flag(tmp_path: Path, arguments: list[str], said: str) -> None:
    data = tmp_path / "data"
    DatasetWriter(data, {"command": "x"}).write_shard(0, example_tables(n_runs=2))
    DatasetWriter(data, {"command": "x"}).finish()
    places = {"DATA": str(data), "OUT": str(tmp_path / "out")}
    result = runner.invoke(app, [places.get(argument, argument) for argument in arguments])
    assert result.exit_code == 2, result.output
    assert said in result.output


def test_a_configuration_error_of_the_command_itself_is_shown_as_it_is() -> None:
    assert command_line_message(ConfigurationError("give either --runs N or --paper"), {}) == (
        "give either --runs N or --paper"
    )


def test_brackets_in_a_message_are_printed_not_read_as_markup(tmp_path: Path) -> None:
    config = tmp_path / "best.toml"
    config.write_text('model = "lloyd"\n[training]\nepochz = 3\n')
    result = runner.invoke(app, ["train", "--config", str(config), "--data", str(tmp_path),
                                 "--out", str(tmp_path / "m.pt")])  # fmt: skip
    assert result.exit_code == 2 and "[training] does not know" in result.output
