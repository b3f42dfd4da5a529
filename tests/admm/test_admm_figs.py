"""The figs command reproduces fig. 4.4 (PNG written, distributed == centralised)."""
import numpy as np
import pytest


@pytest.mark.slow
def test_fig44_writes_png_and_matches_centralised(tmp_path):
    pytest.importorskip('matplotlib')
    from admm_node.figs import fig44
    out = fig44(tmp_path, iterations=300)
    assert (tmp_path / 'fig4_4.png').stat().st_size > 10000
    assert out['diff'] < 1e-5
    np.testing.assert_allclose(out['x_star'][10:12], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out['cost'], out['J_star'], rtol=1e-5)


def test_perturbed_octahedron_has_unit_mean_edges_and_feet_on_ground():
    from admm_node.figs import perturbed_octahedron
    r, x_true, x_unit = perturbed_octahedron(np.random.default_rng(0))
    L = np.linalg.norm(x_true[r.edges[:, 0]] - x_true[r.edges[:, 1]], axis=1)
    assert abs(L.mean() - 1.0) < 0.2 and L.std() > 0.05
    assert np.all(np.abs(x_true[list(r.support), 2]) < 1e-9)
