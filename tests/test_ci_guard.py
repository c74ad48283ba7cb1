"""CI's rules for the test run itself (tests/conftest.py, pyproject.toml), run on small test files of their own in a
pytest of their own: under --fail-on-skip only a `sample_data` test may skip, and only for the sample recordings'
absence (not even that with --require-sample-data); an xfail fails the run; a module that skips itself fails it;
the rules hold across xdist's workers; the default run leaves out the second tier."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CASES = '''
import pytest

@pytest.mark.sample_data
def test_sample_absent():
    pytest.skip("/x/vla-arena-sample absent: the team's sample recordings")

def test_plain_skip_with_the_allowed_words():
    pytest.skip("/x/vla-arena-sample absent: the team's sample recordings")

@pytest.mark.sample_data
def test_sample_skipped_for_another_reason():
    pytest.skip("no VLA-Arena environment")

@pytest.mark.xfail(reason="known to fail")
def test_known_failure():
    assert False

def test_passes():
    pass
'''


def run_pytest(folder: Path, *args: str) -> subprocess.CompletedProcess:
    """A pytest of its own over `folder`, with the project's conftest as a plugin and none of pyproject's options."""
    (folder / "pytest.ini").write_text("[pytest]\nmarkers =\n    sample_data: x\n    long: x\n")
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "tests.conftest", "-p", "no:cacheprovider", "-c",
                           str(folder / "pytest.ini"), "--rootdir", str(folder), str(folder), *args],
                          cwd=REPO, capture_output=True, text=True, timeout=300)


def unexpected(done: subprocess.CompletedProcess) -> list[str]:
    """The test names the guard listed as not allowed."""
    listed = done.stdout.split("--fail-on-skip: ")[1].splitlines()[1:] if "--fail-on-skip: " in done.stdout else []
    return sorted(line.split("::")[-1].split(":")[0] for line in listed if "::" in line)


@pytest.mark.parametrize("workers", ["0", "2"])
def test_only_a_sample_data_test_may_skip_and_only_for_the_sample_recordings(tmp_path, workers):
    (tmp_path / "test_cases.py").write_text(CASES)
    done = run_pytest(tmp_path, "--fail-on-skip", "-n", workers)
    assert done.returncode == 1, done.stdout[-3000:]
    assert unexpected(done) == ["test_known_failure", "test_plain_skip_with_the_allowed_words",
                                "test_sample_skipped_for_another_reason"], done.stdout[-3000:]
    strict = run_pytest(tmp_path, "--fail-on-skip", "--require-sample-data", "-n", workers)
    assert strict.returncode == 1 and unexpected(strict) == ["test_known_failure", "test_plain_skip_with_the_allowed_words",
                                                            "test_sample_absent",
                                                            "test_sample_skipped_for_another_reason"], strict.stdout
    plain = run_pytest(tmp_path, "-n", workers)  # without the flag skips are skips
    assert plain.returncode == 0, plain.stdout[-3000:]


def test_a_module_that_skips_itself_fails_the_run(tmp_path):
    (tmp_path / "test_module.py").write_text("import pytest\npytest.importorskip('no_such_package_here')\n\n"
                                             "def test_x():\n    pass\n")
    (tmp_path / "test_fine.py").write_text("def test_y():\n    pass\n")
    done = run_pytest(tmp_path, "--fail-on-skip", "-n", "0")
    assert done.returncode == 1 and "test_module.py: Skipped: could not import 'no_such_package_here'" in done.stdout, (
        done.stdout[-3000:])


def test_the_readme_test_command_leaves_out_the_second_tier_and_long_runs_it():
    def collected(*args: str) -> set[str]:
        done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-n", "0", "-p",
                               "no:cacheprovider", *args], cwd=REPO, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
        return {line for line in done.stdout.splitlines() if "::" in line}

    first, second = collected(), collected("-m", "long")
    assert first and second and not first & second
    assert any("test_ray_cluster.py::" in t for t in second) and not any("test_ray_cluster.py::" in t for t in first)
    assert any("test_real_pipeline.py::test_the_real_libero_pipeline" in t for t in second)
