"""figure_style.save: the PNG and its PDF from one layout, the PNG as savefig writes it."""

import numpy as np


def _figure():
    from jaxvcs.studies.figure_style import limit_lines, new_figure
    fig, axes = new_figure((6.0, 3.0), ncols=2)
    t = np.linspace(0.0, 1.0, 50)
    axes[0].plot(t, 40.0 * np.sin(6.0 * t), label="v (V)")
    limit_lines(axes[0], 40.0)
    axes[0].legend(loc="best")
    axes[1].semilogy(t, np.exp(-8.0 * t), label="‖X̃‖ (m)")
    axes[1].set(xlabel="t (s)", ylabel="task error (m)", title="a long title over the panel")
    fig.suptitle("two panels")
    return fig


def test_save_png_is_savefigs_and_layout_engine_kept(tmp_path):
    from matplotlib import image, rc_context

    from jaxvcs.studies.figure_style import DPI, save

    fig = _figure()
    engine = fig.get_layout_engine()
    paths = save(fig, str(tmp_path / "a.png"))
    assert paths == [str(tmp_path / "a.png"), str(tmp_path / "a.pdf")]
    assert fig.get_layout_engine() is engine          # the layout engine comes back
    assert open(paths[1], "rb").read(5) == b"%PDF-"
    plain = _figure()                                 # what savefig alone draws
    with rc_context(plain._jaxvcs_style):
        plain.savefig(tmp_path / "b.png", dpi=DPI)
    a, b = image.imread(paths[0]), image.imread(tmp_path / "b.png")
    assert a.shape == b.shape and np.array_equal(a, b)
    save(fig, str(tmp_path / "c.png"))                # saved again: the same figure
    assert np.array_equal(image.imread(tmp_path / "c.png"), a)
