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
    assert obj["events"] == 8 and obj["seed"] == 4 and obj["rate"] == 0.1 and obj["service"] == 1.5
    assert [s["name"] for s in obj["strategies"]] == ["multiclass", "classic", "grid", "start"]
    for s in obj["strategies"]:
        assert s["served"] == 8 and s["failed"] == 0
        assert 0 < s["mean_wait"] <= s["p95_wait"] <= s["max_wait"]
        assert set(s["mean_wait_by_m"]) <= {"1", "2"}
    assert obj["best"] in {s["name"] for s in obj["strategies"]} and obj["notes"]
    rc2, out2, _ = run(base + ["--json"], capsys)
    again = json.loads(out2)
    again.pop("seconds"), obj.pop("seconds")
    assert again == obj                                            # same seed, same numbers
    rc, out, err = run(base, capsys)
    assert rc == 0
    lines = out.splitlines()
    assert "mean wait s" in lines[1] and "p95 wait s" in lines[1] and "served" in lines[1]
    by_label = {s["label"]: s for s in obj["strategies"]}
    for label, s in by_label.items():
        row = next(ln for ln in lines if ln.startswith(label))
        cells = row[len(label):].split()
        assert cells[0] == "8" and cells[1] == "0"
        assert float(cells[3]) == pytest.approx(s["mean_wait"], abs=5e-4)
        assert float(cells[4]) == pytest.approx(s["p95_wait"], abs=5e-4)
    assert any(ln.startswith("note: ") for ln in lines)


def test_subset_of_strategies(tmp_path, capsys):
    p = write(tmp_path, SMALL)
    rc, out, _ = run(["experiment", str(p), "--events", "5", "--seed", "1", "--strategies", "grid,start",
                      "--json", "--cache-dir", str(tmp_path)], capsys)
    assert rc == 0
    assert [s["name"] for s in json.loads(out)["strategies"]] == ["grid", "start"]


@pytest.mark.parametrize("extra, text, needle", [
    ([], None, "cannot"),                                              # missing file
    ([], "[arena]\nsize = [4.0, 3.0]\nresolution = 0.1\n", "events"),    # broken scenario
    (["--strategies", "multiclass,best"], SMALL, "strategies"),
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
                                  ["--events", "3", "--seed", "1", "--service", "-1"]])
def test_bad_arguments_are_one_line_exit_2(tmp_path, capsys, args):
    p = write(tmp_path, SMALL)
    with pytest.raises(SystemExit) as exc:
        main(["experiment", str(p), *args])
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and out == "" and err.count("\n") == 1 and "error:" in err
