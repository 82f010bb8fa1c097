"""The command line: `jaxsens --version`, and one clear line for an output folder it cannot
write or a file of optima that is not there."""

import subprocess
import sys

import jaxsens as js


def _jaxsens(*args):
    return subprocess.run([sys.executable, "-m", "jaxsens", *args], capture_output=True, text=True, timeout=120)


def test_version_is_the_installed_packages():
    done = _jaxsens("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"jaxsens {js.__version__}"
    assert js.__version__[0].isdigit()


def test_an_output_folder_that_cannot_be_made_is_one_line_and_exit_status_2(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    done = _jaxsens("reproduce", "--quick", "--out", str(blocker / "out"))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert "cannot create the output folder" in lines[0] and "--out" in lines[0]


def test_the_reproduce_help_says_what_it_writes_and_how_long_it_takes():
    done = _jaxsens("reproduce", "--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.split())
    assert "fig1.png" in text and "results.json" in text and "minute" in text


def test_the_commands_on_saved_optima_name_a_missing_file_in_one_line(tmp_path):
    for command in ("sweep", "bounded", "figure5"):
        done = _jaxsens(command, str(tmp_path / "solutions.eqx"), "--out", str(tmp_path / "out"))
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith(f"jaxsens {command}: no file") and "jaxsens reproduce" in lines[0]
