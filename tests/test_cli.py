import subprocess
import sys

from typer.testing import CliRunner

from phenoskel import __version__
from phenoskel.cli import app

runner = CliRunner()


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"phenoskel {__version__}"


def test_help_lists_command_groups():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in ("demo", "skeletonize", "synth", "seg", "vine"):
        assert name in result.output


def test_help_does_not_import_heavy_modules():
    # --help must answer fast: the heavy libraries are imported inside command bodies only.
    code = (
        "import sys; from phenoskel.cli import app; "
        "heavy = [m for m in ('numpy', 'torch', 'open3d', 'cv2', 'scipy', 'matplotlib') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
