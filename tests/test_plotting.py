"""noodlesim.plotting: headless figures written atomically."""

from noodlesim.plotting import pyplot, save_figure

import pytest


def _figure():
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [1, 0])
    return plt, fig


def test_a_figure_is_written_whole_into_a_new_folder_and_closed(tmp_path):
    plt, fig = _figure()
    direct = tmp_path / "direct.png"
    fig.savefig(direct, dpi=50)
    out = save_figure(fig, tmp_path / "new" / "deeper" / "line.png", dpi=50)
    assert out.read_bytes() == direct.read_bytes() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.number not in plt.get_fignums()
    assert sorted(p.name for p in out.parent.iterdir()) == ["line.png"]  # no temporary file left
    assert plt.get_backend().lower() == "agg"


def test_a_wrong_suffix_is_named_and_writes_nothing(tmp_path):
    plt, fig = _figure()
    with pytest.raises(ValueError, match=r"line\.txt: the suffix must be one of .*\bpdf, .*\bpng, .*\bsvg\b"):
        save_figure(fig, tmp_path / "line.txt")
    assert list(tmp_path.iterdir()) == [] and fig.number not in plt.get_fignums()


def test_a_failed_save_keeps_the_figure_already_there(tmp_path):
    plt, fig = _figure()
    out = save_figure(fig, tmp_path / "line.png", dpi=40)
    before = out.read_bytes()
    _, fig = _figure()
    with pytest.raises(TypeError):
        save_figure(fig, out, dpi=40, no_such_option=1)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["line.png"]


def test_a_path_without_a_suffix_gets_png_as_savefig_gives_it(tmp_path):
    plt, fig = _figure()
    out = save_figure(fig, tmp_path / "curve")
    assert out == tmp_path / "curve.png" and out.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curve.png"]
