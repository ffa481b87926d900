"""Every command in docs/*.md that is in a ```sh block runs as written (from the repository root).

A line starting with `! ` must fail (the docs show a failing run on purpose). Blocks marked
```text are shown but not run here (they need vcan0, root or a real CAN adapter; the vcan ones are
run by tools/vcan-check.sh in a VM).
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md"))


def commands(page: Path) -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", page.read_text(), flags=re.S)
    return [line for block in blocks for line in block.splitlines() if line.strip() and not line.startswith("#")]


@pytest.fixture(autouse=True)
def clean_runs():
    yield
    for path in (ROOT / "runs").glob("docs-*"):
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink()


def test_every_page_has_commands():
    assert {p.name for p in PAGES} >= {"traces.md", "harness.md", "vcan.md", "sweep.md"}
    assert all(commands(p) for p in PAGES if p.name != "vcan.md")


@pytest.mark.bus
@pytest.mark.parametrize("page", [p for p in PAGES if commands(p)], ids=lambda p: p.name)
def test_the_commands_of_a_page_run_as_written(page):
    for line in commands(page):
        must_fail = line.startswith("! ")
        command = line[2:] if must_fail else line
        proc = subprocess.run(["bash", "-o", "pipefail", "-c", command], cwd=ROOT, capture_output=True, text=True,
                              timeout=600)
        if must_fail:
            assert proc.returncode != 0, f"{page.name}: expected to fail: {command}"
        else:
            # `| head` closes the pipe early: that SIGPIPE (141) is the reader's choice, not a failure
            ok = proc.returncode == 0 or ("| head" in command and proc.returncode == 141)
            assert ok, f"{page.name}: {command}\n{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}"


def readme_commands() -> list[str]:
    block = re.search(r"```sh\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_ci_runs_exactly_the_readme_s_test_command():
    """The README opens with the two fresh-machine commands; `.ci/run` runs the second as written."""
    main_job, tests = readme_commands()
    assert main_job.startswith("./tools/setup.sh && ") and tests.startswith("./tools/setup.sh && ")
    assert tests + " || exit 1" in (ROOT / ".ci" / "run").read_text()


def test_the_readme_is_a_user_s_document():
    """Short, and no run logs: no dates, commit hashes or words of a working diary."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    diary = re.findall(r"\b(?:20\d\d-\d\d-\d\d|today|yesterday|this session|[0-9a-f]{7,40})\b", text, flags=re.I)
    assert not diary, diary
