"""geoortho.synthetic.stereo_scenes: the scenes tests/test_stereo_fusion.py and benchmarks/stereo_fusion.py share
(the scenes themselves are measured there); here the tower edit, on a terrain alone (no rendering)."""

import numpy as np

from geoortho.synthetic import make_terrain
from geoortho.synthetic.stereo_scenes import BLOCK_CENTRE_XY, with_tower


def test_with_tower_adds_one_tall_building_at_the_centre():
    t = make_terrain(seed=3, n_buildings=40)
    e = with_tower(t, side_m=3.0, tall_m=30.0)
    tower = e.buildings[-1]
    x, y = e.grid.xy()
    under = tower.contains(x, y)
    assert under.sum() == 12 * 12                                     # 3 m at 0.25 m posts
    cx, cy = BLOCK_CENTRE_XY
    assert (tower.xmin + tower.xmax) / 2 == cx and (tower.ymin + tower.ymax) / 2 == cy
    assert tower.roof_h_m == float(t.dtm[under].max()) + 30.0
    assert np.all(e.dsm[under] == tower.roof_h_m) and np.array_equal(e.dtm, t.dtm)
    # the buildings within 2 m of the tower are gone, the others kept as they were
    near = [b for b in t.buildings if b.xmin < tower.xmax + 2 and b.xmax > tower.xmin - 2
            and b.ymin < tower.ymax + 2 and b.ymax > tower.ymin - 2]
    assert e.buildings[:-1] == tuple(b for b in t.buildings if b not in near)
    away = ~under & ~np.any([b.contains(x, y) for b in near], axis=0) if near else ~under
    np.testing.assert_array_equal(e.dsm[away], t.dsm[away])
