"""A numerical failure of the filter is exit 7 with one line, never bad input (2) or a
traceback."""
from __future__ import annotations

from harness import cli
from harness.nav import filter as nav_filter


def test_numerical_failure_is_its_own_exit_code(monkeypatch, capsys):
    def broken(args):
        raise nav_filter.NumericalFailure("covariance not positive definite at t = 12.0 s")

    parser = cli.build_parser()
    args = parser.parse_args(["list", "imu"])
    monkeypatch.setattr(cli, "build_parser", lambda: _Fixed(parser, args, broken))
    code = cli.main(["list", "imu"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_NUMERICAL == 7
    assert "numerical failure" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


class _Fixed:
    def __init__(self, parser, args, func):
        self.args = args
        args.func = func

    def parse_args(self, argv):
        return self.args
