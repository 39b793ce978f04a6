"""CLI: `groundstation lissajous` and `groundstation pathfollow-compare`."""
import pytest

from groundstation.app.cli import main


def test_lissajous_command_prints_errors_and_writes_plots(tmp_path, capsys):
    rc = main(["lissajous", "--drones", "1", "--size", "0.5", "0.5", "--plot", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    row = next(line for line in out.splitlines() if line.startswith("cf1"))
    max_cm, rms_cm = (float(v) for v in row.split()[1:3])
    assert 0 < rms_cm <= max_cm < 6.0
    pngs = sorted(p.name for p in tmp_path.iterdir())
    assert pngs == ["lissajous_1_error.png", "lissajous_1_path.png"]
    assert all((tmp_path / p).stat().st_size > 10_000 for p in pngs)


@pytest.mark.parametrize("argv, text", [
    (["lissajous", "--drones", "0"], "--drones"),
    (["lissajous", "--size", "0.1", "1"], "--size"),
    (["pathfollow-compare", "--methods", "radius,warp"], "warp"),
    (["lissajous", "--config", "/nonexistent.toml"], "nonexistent"),
])
def test_bad_input_is_one_line_exit_2(argv, text, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1


def test_compare_command_table(capsys):
    rc = main(["pathfollow-compare", "--methods", "cross_track,error_radius", "--no-obstacles", "--size", "0.5", "0.5"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 0
    rows = [line for line in out if line.startswith("| cross_track") or line.startswith("| error_radius")]
    assert len(rows) == 2 and all(len(r.split("|")) == 6 for r in rows)
