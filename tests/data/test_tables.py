"""Logs as spreadsheets and field instruments write them (issue 10D)."""

import numpy as np
import pytest
from tests.data.test_loader_faults import track_log

from aslap.data.survey import load_survey
from aslap.data.tables import read_table, sniff
from aslap.errors import InputError


def test_sniff_delimiters_and_decimal_marks():
    assert sniff(["a,b,c", "1.5,2,3"]) == (",", ".")
    assert sniff(["a;b;c", "1,5;2,25;3"]) == (";", ",")
    assert sniff(["a;b;c", "1.5;2.25;3"]) == (";", ".")
    assert sniff(["a\tb", "1,5\t2,5"]) == ("\t", ",")
    # A quoted comma does not split a field.
    assert sniff(["a,b", '"x, y",2']) == (",", ".")
    assert sniff(["just one column", "1"]) == (None, ".")


def test_a_french_excel_export_reads_like_the_original(tmp_path):
    df = track_log(tmp_path / "log.csv")
    plain = load_survey(tmp_path / "log.csv")
    text = df.to_csv(sep=";", index=False, decimal=",")
    text = text.replace("temp_c", "Temp °C")
    (tmp_path / "fr.csv").write_bytes(text.replace("\n", "\r\n").encode("cp1252"))
    fr = load_survey(tmp_path / "fr.csv", observables=("Temp °C", "ph"), latent="orp")
    np.testing.assert_array_equal(fr.xy, plain.xy)
    np.testing.assert_array_equal(fr.values.to_numpy(), plain.values.to_numpy())
    assert any("read as cp1252" in r for r in fr.remarks)
    assert "semicolon-delimited with decimal commas" in fr.remarks
    assert plain.remarks == ()


def test_the_cli_notes_how_a_file_was_read(tmp_path, capsys):
    from aslap.cli import main

    df = track_log(tmp_path / "log.csv", n=200)
    (tmp_path / "fr.csv").write_bytes(df.to_csv(sep=";", index=False, decimal=",").encode("cp1252"))
    code = main(
        ["fit", "--data", str(tmp_path / "fr.csv"), "--grid", "6x6", "--out", str(tmp_path / "m")]
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"note: {tmp_path / 'fr.csv'}: semicolon-delimited with decimal commas" in err


def test_binary_and_one_column_files_are_not_csv(tmp_path):
    (tmp_path / "b.csv").write_bytes(b"PK\x03\x04\x00\x00binary")
    with pytest.raises(InputError, match="not a text file"):
        read_table(tmp_path / "b.csv")
    (tmp_path / "j.csv").write_text('{"a": 1}\n')
    with pytest.raises(InputError, match="not a CSV"):
        read_table(tmp_path / "j.csv")
