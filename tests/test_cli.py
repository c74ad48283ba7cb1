import pytest
from typer.testing import CliRunner

from premover_data import __version__
from premover_data.cli.app import app

runner = CliRunner()


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"premover-data {__version__}"


@pytest.mark.parametrize("command", ["demos", "verify", "inspect"])
def test_every_command_has_help(command):
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0
    assert "--help" in result.output and len(result.output.splitlines()) > 5


def test_inspect_reports_bad_demo_as_one_line(demo_file, tmp_path):
    import h5py

    from tests.factories import copy_file

    bad = copy_file(demo_file, tmp_path / "x_demo.hdf5")
    with h5py.File(bad, "a") as f:
        del f["data/demo_0"].attrs["model_file"]
    result = runner.invoke(app, ["inspect", str(demo_file), str(bad)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert lines[0].startswith(f"{demo_file}: 2 demos, libero, libero/libero_spatial, 'pick up the black bowl")
    assert f"{bad}: demo_0: missing attribute 'model_file'" in lines
    assert any(line.startswith(f"{bad}: 1 demos") for line in lines)
