"""A user's clone has no ../shared: the tests that need it skip with the reason, and only the
conftest's fixtures reach it, so a new test cannot forget to."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: "shared" as a path part or a string: how a test would spell the folder around the fixtures.
SPELLS_THE_FOLDER = re.compile(r"""(?:['"/\\]|\.\.)shared(?:['"/\\])""")
#: The files allowed to: the fixtures, and this check.
ALLOWED = {ROOT / "tests" / "conftest.py", Path(__file__).resolve()}


def test_only_the_conftest_reaches_the_shared_folder() -> None:
    spelled = [
        f"{path.relative_to(ROOT)}:{number}: {line.strip()}"
        for path in sorted((ROOT / "tests").rglob("*.py"))
        if path not in ALLOWED
        for number, line in enumerate(path.read_text().splitlines(), start=1)
        if SPELLS_THE_FOLDER.search(line)
    ]
    assert not spelled, "use the lab_runs or reference_sample fixture instead:\n" + "\n".join(
        spelled
    )


def test_the_check_sees_the_ways_a_test_would_spell_it() -> None:
    for line in (
        'Path(__file__).parents[2] / "shared" / "lab-runs"',
        "Path('../shared/lab-runs')",
        'ROOT.parent / "shared"',
    ):
        assert SPELLS_THE_FOLDER.search(line), line
    assert not SPELLS_THE_FOLDER.search('"""Fixtures several test modules share."""')


def test_with_an_empty_shared_folder_its_tests_skip_naming_it(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "tests", "-m", "needs_shared", "--shared",
         str(tmp_path), "-q", "-rs", "-p", "no:cacheprovider"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    summary = output.strip().splitlines()[-1]
    assert re.match(r"\d+ skipped, \d+ deselected", summary), summary
    assert int(summary.split()[0]) >= 25, summary  # every test of lab runs and the sample
    reasons = [line for line in output.splitlines() if line.startswith("SKIPPED")]
    assert reasons and all("needs ../shared/" in line for line in reasons), output
