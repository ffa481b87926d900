"""Every command in docs/*.md that is in a ```sh block runs as written (from the repository root).

A line starting with `! ` must fail (the docs show a failing run on purpose). Blocks marked
```text are shown but not run here (they need vcan0, root or a real CAN adapter; the vcan ones are
run by tools/vcan-check.sh in a VM). The bus lane runs every page's commands but the long ones: the
acceptance harness's own runs (`pytest harness/...`), which the README's test command runs whole
against our HCU, and the whole look-ahead study (1160 closed-loop runs on both cores, which would
starve the real-time runs beside it; `tests/test_study.py` runs the command on a small grid). The
soak lane runs the pages that have such runs, every command of them.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md"))
HARNESS_RUN = re.compile(r"-m pytest\b.*\sharness(?:/\S*)?(?:\s|$)")   # harness/ as an argument
WHOLE_STUDY = re.compile(r"isg-hil study lookahead(?!.*--cycle)")        # the default grid: every cycle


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


def run_as_written(where: str, line: str) -> None:
    must_fail = line.startswith("! ")
    command = line[2:] if must_fail else line
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", command], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    if must_fail:
        assert proc.returncode != 0, f"{where}: expected to fail: {command}"
    else:
        # `| head` closes the pipe early: that SIGPIPE (141) is the reader's choice, not a failure
        ok = proc.returncode == 0 or ("| head" in command and proc.returncode == 141)
        assert ok, f"{where}: {command}\n{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}"


def long_run(line: str) -> bool:
    """A command the soak lane runs and the bus lane leaves out."""
    return HARNESS_RUN.search(line) is not None or WHOLE_STUDY.search(line) is not None


WITH_LONG_RUNS = [p for p in PAGES if any(map(long_run, commands(p)))]


@pytest.mark.bus
@pytest.mark.xdist_group("test_docs")    # one worker: clean_runs removes every runs/docs-* after each page
@pytest.mark.parametrize("page", [p for p in PAGES if commands(p)], ids=lambda p: p.name)
def test_the_commands_of_a_page_run_as_written(page):
    for line in commands(page):
        if not long_run(line):
            run_as_written(page.name, line)


@pytest.mark.soak
@pytest.mark.parametrize("page", WITH_LONG_RUNS, ids=lambda p: p.name)
def test_a_page_with_long_runs_runs_as_written(page):
    for line in commands(page):
        run_as_written(page.name, line)


def test_the_long_runs_of_the_docs_are_told_apart():
    """What the bus lane leaves to the soak lane is the harness's runs and the whole study, nothing else."""
    assert long_run(".venv/bin/python -m pytest harness/test_diagnostics.py --time-scale 3 -q")
    assert long_run("! .venv/bin/python -m pytest -q harness --hcu-cmd x")
    assert long_run(".venv/bin/isg-hil study lookahead --out runs/paper/lookahead")
    assert not long_run(".venv/bin/isg-hil study lookahead --cycle ece15 --t-ad 0.5,1 --out runs/docs-study")
    assert not long_run(".venv/bin/isg-hil run --to 20 --time-scale 3 --no-ui --out runs/docs-harness")
    assert not long_run(".venv/bin/python -m pytest -q tests/test_codec.py --harness-out runs/x")
    assert {p.name for p in WITH_LONG_RUNS} >= {"harness.md", "diagnostics.md", "results.md"}


@pytest.mark.bus
@pytest.mark.xdist_group("test_docs")
def test_the_readme_s_tour_runs_as_written():
    """Every command of the README's sh blocks after its first (the two fresh-machine commands, which are
    CI itself) runs as written from the repository root."""
    tour = commands(ROOT / "README.md")[2:]
    assert tour
    try:
        for line in tour:
            run_as_written("README.md", line)
    finally:
        for path in (ROOT / "runs").glob("tour-*"):
            shutil.rmtree(path, ignore_errors=True)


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


def test_benchmarks_md_holds_the_table_the_benchmark_writes():
    """BENCHMARKS.md's table is `isg-hil benchmark --quick --markdown BENCHMARKS.md`'s: between its
    markers, one row per figure the code defines, in its order (a figure added and not rerun fails)."""
    from isg_hil import benchmarks

    text = (ROOT / "BENCHMARKS.md").read_text()
    assert benchmarks.BEGIN in text and benchmarks.END in text
    block = text.split(benchmarks.BEGIN, 1)[1].split(benchmarks.END, 1)[0]
    rows = [line.split("|")[1].strip() for line in block.splitlines() if line.startswith("| ")][1:]
    assert rows == [name for name, *_ in benchmarks.ROWS]
    assert "Machine: " in block


def test_the_markdown_table_replaces_only_what_lies_between_its_markers(tmp_path):
    from isg_hil import benchmarks

    page = tmp_path / "B.md"
    page.write_text(f"# before\n\n{benchmarks.BEGIN}\nold table\n{benchmarks.END}\n\n## after\n")
    benchmarks.write_markdown(page, {"quick": True, "codec_encode_us": 0.7, "codec_baseline_strict_encode_us": 1.0})
    text = page.read_text()
    assert text.startswith("# before\n\n") and text.endswith("## after\n") and "old table" not in text
    assert "| encode per frame | 0.7 us | 1 us | 0.70 |" in text
