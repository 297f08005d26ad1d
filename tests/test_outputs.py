"""Output plumbing of the theory half: atomic files, Table 1 files, Fig. 2, provenance."""

import os

import pandas as pd
import pytest

import soilimpact
from soilimpact.outputs.figures.fig2_theory import plot_fig2
from soilimpact.outputs.tables import write_table1
from soilimpact.stages.atomic import atomic_write

PAPER = {"a": 0.11, "b": 0.17, "rho": 1.8}
SI = {"a": 1.1e-7, "b": 1.7e-7, "rho": 1800.0}


def test_atomic_write_replaces_only_when_complete(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    with atomic_write(target) as handle:
        handle.write("first")
        assert not target.exists()  # nothing visible until the block ends
    assert target.read_text() == "first"
    with pytest.raises(RuntimeError):
        with atomic_write(target) as handle:
            handle.write("half")
            raise RuntimeError("killed")
    assert target.read_text() == "first"  # the old file survives a failed write
    assert os.listdir(target.parent) == ["out.txt"]  # and no temporary is left behind
    assert (target.stat().st_mode & 0o777) == 0o666 & ~_umask()


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_atomic_write_binary(tmp_path):
    with atomic_write(tmp_path / "b.bin", "wb") as handle:
        handle.write(b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(tmp_path / "c.txt", "a"):
            pass


def test_table1_files_follow_the_contract(tmp_path):
    write_table1(tmp_path / "table1.csv", tmp_path / "table1.md", PAPER, SI, [1, 2, 3, 4, 5])
    table = pd.read_csv(tmp_path / "table1.csv")
    assert list(table.columns) == ["group", "v0_m_s", "eps1", "d0_over_d"]
    assert list(table["eps1"].round(3)) == [0.322, 0.484, 0.565, 0.606, 0.626]
    markdown = (tmp_path / "table1.md").read_text()
    assert "| Group 1 | 1 | 0.322 | 0.721 |" in markdown
    assert "consistent SI" in markdown and "| Group 1 | 1 | 0.0139 | 0.9928 |" in markdown


def test_fig2_writes_png_and_pdf(tmp_path):
    plot_fig2(PAPER, SI, [1, 2, 3, 4, 5], 6.0, tmp_path / "fig2.png", tmp_path / "fig2.pdf")
    assert (tmp_path / "fig2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "fig2.pdf").read_bytes()[:5] == b"%PDF-"


def test_code_version_without_git(monkeypatch):
    monkeypatch.setenv("PATH", "")  # no git binary to be found
    assert soilimpact.code_version() == soilimpact.__version__ == "0.1.0"
