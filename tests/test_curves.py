"""python -m trainers.common.curves: curves from the csv logger's files."""

from __future__ import annotations

import csv

from PIL import Image

from trainers.common.curves import main, read_scalar


def _log(run, metric, rows):
    path = run / "logs" / "exp" / "scalars" / f"{metric}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{s},{v}\n" for s, v in rows))


def test_curves_png_and_points(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _log(a, "train/ev", [(1024, 0.1), (2048, 0.5)])
    _log(b, "train/ev", [(1024, 0.2)])
    assert read_scalar(a, "train/ev") == [(1024.0, 0.1), (2048.0, 0.5)]
    assert main(["--run", f"A={a}", "--run", f"B={b}", "--metric", "train/ev", "--out", str(tmp_path / "ev.png")]) == 0
    with Image.open(tmp_path / "ev.png") as image:
        image.verify()
    rows = list(csv.reader(open(tmp_path / "ev.csv")))
    assert rows[0] == ["run", "metric", "step", "value"] and ["A", "train/ev", "2048.0", "0.5"] in rows and len(rows) == 4
    capsys.readouterr()
    assert main(["--run", f"A={a}", "--metric", "train/missing", "--out", str(tmp_path / "x.png")]) == 2
    assert "no csv log of 'train/missing'" in capsys.readouterr().err
