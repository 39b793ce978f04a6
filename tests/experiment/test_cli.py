"""`groundstation experiment`: table and JSON output, determinism, bad input -> one line, exit 2."""
import json

import pytest

from groundstation.app.cli import main
from tests.experiment.helpers import SMALL


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_and_table_output(tmp_path, capsys, shared_cache):
    p = write(tmp_path, SMALL)
    base = ["experiment", str(p), "--events", "8", "--seed", "4", "--rate", "0.1", "--service", "1.5",
            "--restarts", "4", "--cache-dir", str(shared_cache)]
    rc, out, err = run(base + ["--json"], capsys)
    assert rc == 0 and out.count("\n") == 1
    obj = json.loads(out)
    assert obj["events"] == 8 and obj["seeds"] == [4] and obj["service"] == 1.5 and obj["baseline"] == "fcfs"
    (level,) = obj["levels"]
    assert level["rate"] == 0.1 and 0 < level["utilisation"] < 1
    assert [s["placement"] for s in level["settings"]] == ["multiclass", "classic", "grid", "start"]
    for s in level["settings"]:
        assert s["policy"] == "fcfs" and s["served"] == 8 and s["failed"] == 0
        assert 0 < s["mean_wait"] <= s["p95_wait"] <= s["max_wait"]
        assert set(s["by_class"]) <= {"1", "2"} and s["max_overtaken"] == 0.0
        assert s["mean_wait_ci"] == [None, None]             # one seed: no interval
    assert obj["notes"]
    rc2, out2, _ = run(base + ["--json"], capsys)
    again = json.loads(out2)
    again.pop("seconds"), obj.pop("seconds")
    for o in (obj, again):
        for s in o["levels"][0]["settings"]:
            s.pop("seconds")
    assert again == obj                                            # same seed, same numbers
    rc, out, err = run(base, capsys)
    assert rc == 0
    lines = out.splitlines()
    head = next(ln for ln in lines if ln.startswith("placement"))
    assert "mean wait s" in head and "p95 s" in head and "m=1 mean/p95/max s" in head and "overtaken" in head
    for s in obj["levels"][0]["settings"]:
        label = {"multiclass": "multi-class coverage ", "classic": "classic coverage", "grid": "static uniform grid",
                 "start": "parked at start"}[s["placement"]]
        row = next(ln for ln in lines if ln.startswith(label))
        cells = row.split("FCFS", 1)[1].split()
        assert cells[0] == "8" and cells[1] == "0"
        assert float(cells[2]) == pytest.approx(s["mean_wait"], abs=5e-4)
    assert any(ln.startswith("note: ") for ln in lines)


def test_a_study_of_policies_seeds_and_utilisations(tmp_path, capsys, shared_cache):
    p = write(tmp_path, SMALL)
    png = tmp_path / "cdf.png"
    rc, out, err = run(["experiment", str(p), "--events", "12", "--seeds", "1..3", "--utilisation", "0.3,0.6",
                        "--policies", "fcfs,sequential", "--placements", "grid", "--restarts", "4",
                        "--cache-dir", str(shared_cache), "--cdf", str(png), "--json"], capsys)
    assert rc == 0
    obj = json.loads(out)
    assert obj["seeds"] == [1, 2, 3] and [lv["utilisation"] for lv in obj["levels"]] == [0.3, 0.6]
    r1, r2 = (lv["rate"] for lv in obj["levels"])
    assert r2 == pytest.approx(2 * r1)                              # nominal utilisation is linear in the rate
    for lv in obj["levels"]:
        fcfs, seq = lv["settings"]
        assert (fcfs["policy"], seq["policy"]) == ("fcfs", "sequential")
        assert len(seq["per_seed"]) == 3 and "vs_baseline" not in fcfs
        vs = seq["vs_baseline"]
        diffs = [a["mean_wait"] - b["mean_wait"] for a, b in zip(seq["per_seed"], fcfs["per_seed"])]
        assert vs["diff"] == pytest.approx(sum(diffs) / 3)
        assert vs["ci"][0] <= vs["diff"] <= vs["ci"][1]
        assert seq["mean_wait_ci"][0] <= seq["mean_wait"] <= seq["mean_wait_ci"][1]
        assert seq["plan_ms"]["count"] > 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_subset_of_strategies(tmp_path, capsys):
    p = write(tmp_path, SMALL)
    rc, out, _ = run(["experiment", str(p), "--events", "5", "--seed", "1", "--strategies", "grid,start",
                      "--json", "--cache-dir", str(tmp_path)], capsys)
    assert rc == 0
    assert [s["placement"] for s in json.loads(out)["levels"][0]["settings"]] == ["grid", "start"]


@pytest.mark.parametrize("extra, text, needle", [
    ([], None, "cannot"),                                              # missing file
    ([], "[arena]\nsize = [4.0, 3.0]\nresolution = 0.1\n", "events"),    # broken scenario
    (["--strategies", "multiclass,best"], SMALL, "placements"),
    (["--policies", "fcfs,edf"], SMALL, "policies"),
    (["--policies", "fcfs", "--baseline", "sequential"], SMALL, "baseline"),
    (["--cdf", "/nonexistent/dir/x.png"], SMALL, "--cdf"),
    ([], SMALL.replace("size = [4.0, 3.0]", "size = [4.0]").replace("[[arena.obstacle]]\nmin = [1.9, 0.0]\n"
                                                                    "max = [2.1, 1.8]\n", "")
     .replace("mean = [3.0, 1.0]", "mean = [3.0]").replace("sigma = [0.4, 0.4]", "sigma = [0.4]")
     .replace("start = [[0.3, 0.3], [0.6, 0.3], [0.9, 0.3]]", ""), "2-D or 3-D"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, extra, text, needle):
    p = tmp_path / "missing.toml" if text is None else write(tmp_path, text)
    rc, out, err = run(["experiment", str(p), "--events", "3", "--seed", "0", "--cache-dir", str(tmp_path)] + extra,
                       capsys)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("groundstation experiment: error:") and needle in err


@pytest.mark.parametrize("args", [["--events", "0", "--seed", "1"], ["--events", "3"],
                                  ["--events", "3", "--seed", "x"], ["--events", "3", "--seed", "1", "--rate", "nan"],
                                  ["--events", "3", "--seed", "1", "--service", "-1"],
                                  ["--events", "3", "--seeds", "3..1"], ["--events", "3", "--seeds", "1,1"],
                                  ["--events", "3", "--seed", "1", "--seeds", "2"],
                                  ["--events", "3", "--seed", "1", "--rate", "0.1", "--utilisation", "0.5"],
                                  ["--events", "3", "--seed", "1", "--rate", "0.1,x"]])
def test_bad_arguments_are_one_line_exit_2(tmp_path, capsys, args):
    p = write(tmp_path, SMALL)
    with pytest.raises(SystemExit) as exc:
        main(["experiment", str(p), *args])
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and out == "" and err.count("\n") == 1 and "error:" in err
