"""Running the ``sandwarp`` command in-process for tests."""

from sandwarp.cli.main import main


def run_cli(argv, capsys):
    """(exit code, stdout, stderr) of ``sandwarp ARGV`` run in this process."""
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err
