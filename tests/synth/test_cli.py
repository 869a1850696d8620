"""`lesionmap synth OUT ...` writes a procedure and, with --preview, a contact sheet."""

import json

import cv2

from app.cli import main


def test_synth_command_writes_a_procedure_and_a_preview(tmp_path, capsys):
    out = tmp_path / "proc"
    rc = main(["synth", str(out), "--frames", "16", "--size", "64x48", "--lesions", "1", "--seed", "4",
               "--preview"])
    assert rc == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["video"]["frame_count"] == 16 and (m["video"]["width"], m["video"]["height"]) == (64, 48)
    sheet = cv2.imread(str(out / "preview.png"))
    assert sheet is not None and sheet.shape[0] > 48
    assert "wrote 16 frames" in capsys.readouterr().out


def test_synth_command_rejects_odd_sizes(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["synth", str(tmp_path / "x"), "--size", "65x48"])
