"""bench/compare.py: the before/after table of two bench results."""
import json
import sys
import pathlib

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench"))
import compare  # noqa: E402


def result(gru_fp32: float, extra: dict | None = None) -> dict:
    update = {"gru": {"cpu": {"fp32": gru_fp32, "bf16": 0.5}}, **(extra or {})}
    return {"update_seconds": update,
            "world_model_seconds": {"gru": {"cpu": {"fp32": gru_fp32 / 2, "bf16": 0.25}}}}


def test_ratio_is_after_over_before_and_new_rows_are_named():
    text = compare.table(result(2.0), result(1.0, {"ode_new": {"cpu": {"fp32": 3.0}}}))
    gru_fp32 = next(line for line in text.splitlines() if line.startswith("| gru | cpu | fp32"))
    cells = [c.strip() for c in gru_fp32.strip("|").split("|")]
    assert cells[3:6] == ["2.000", "1.000", "0.50"]  # update: before, after, after / before
    assert cells[6:9] == ["1.000", "0.500", "0.50"]  # world model
    assert "median 0.75 over 2 rows" in text  # fp32 0.50 and bf16 1.00
    assert "rows only in the after run: ode_new/cpu" in text


def test_unreadable_input_is_one_line_error(tmp_path, capsys):
    good = tmp_path / "a.json"
    good.write_text(json.dumps(result(1.0)))
    bad = tmp_path / "b.json"
    bad.write_text("{not json")
    assert compare.main([str(good), str(bad)]) == 2
    assert capsys.readouterr().err.startswith("error:")


import ab  # noqa: E402


def test_ab_table_is_the_median_over_rounds():
    before = [{"cpu/gru/fp32": 1.0}, {"cpu/gru/fp32": 3.0}, {"cpu/gru/fp32": 2.0}]
    after = [{"cpu/gru/fp32": 1.0}, {"cpu/gru/fp32": 1.0}, {"cpu/gru/fp32": 9.0}]
    assert "| cpu | gru | fp32 | 2.000 | 1.000 | 0.50 |" in ab.table(before, after)


def test_ab_refuses_a_folder_that_is_not_a_checkout(tmp_path, capsys):
    assert ab.main(["--before", str(tmp_path), "--after", "."]) == 2
    assert "is not a checkout of this project" in capsys.readouterr().err


def test_ab_runs_both_checkouts_end_to_end(tmp_path, capsys):
    """One round of the cpu preset, this checkout against itself: a table row per setting."""
    root = pathlib.Path(__file__).resolve().parents[2]
    out = tmp_path / "ab.json"
    assert ab.main(["--before", str(root), "--after", str(root), "--rounds", "1",
                    "--updates", "1", "--presets", "cpu", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for variant in ("gru", "ode"):
        for precision in ("fp32", "bf16"):
            assert f"| cpu | {variant} | {precision} |" in text
    times = json.loads(out.read_text())
    assert len(times["before"]) == len(times["after"]) == 1
    assert all(seconds > 0 for seconds in times["after"][0].values())
