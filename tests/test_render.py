"""The rasteriser: view geometry, image orientation, what is drawn per frame."""

import numpy as np
import pytest

from pipeline.sim import PinballGame
from pipeline.sim.render import (
    Renderer,
    flipper_view,
    get_renderer,
    render_gray,
    render_rgb,
    table_view,
)


@pytest.fixture
def game():
    return PinballGame("default", seed=0)


def _pixel(view, size, x, y):
    """(row, col) of playfield point (x, y) in a ``size`` x ``size`` image of ``view``."""
    x0, x1, y0, y1 = view
    return int((y1 - y) / (y1 - y0) * size), int((x - x0) / (x1 - x0) * size)


def test_flipper_view_of_the_default_table_is_the_thesis_camera_area(game):
    x0, x1, y0, y1 = flipper_view(game.pf)
    left, right = game.pf.flippers["left"], game.pf.flippers["right"]
    # Both bats whole, with room for a ball around them, as the thesis' Figure 3.1 viewport.
    reach = left.length + left.tip_radius + 2 * game.pf.ball.radius
    assert x0 < left.pivot[0] - left.base_radius - game.pf.ball.radius
    assert x1 > right.pivot[0] + right.base_radius + game.pf.ball.radius
    assert y0 < left.pivot[1] - 0.6 * reach
    assert y1 > left.pivot[1] + reach
    assert x1 - x0 == pytest.approx(y1 - y0)  # square pixels in a square image


def test_flipper_view_follows_the_flipper_pivots(game):
    pf = game.pf
    flippers = {
        s: f.model_copy(update={"pivot": (f.pivot[0] + 0.05, f.pivot[1] + 0.02)})
        for s, f in pf.flippers.items()
    }
    moved = pf.model_copy(update={"flippers": flippers})
    a, b = np.array(flipper_view(pf)), np.array(flipper_view(moved))
    assert b - a == pytest.approx([0.05, 0.05, 0.02, 0.02])


def test_gray_frame_is_84x84_uint8_with_the_ball_where_it_is(game):
    empty = render_gray(game).copy()
    assert empty.shape == (84, 84) and empty.dtype == np.uint8
    view = flipper_view(game.pf)
    for x, y in ((0.02, 0.24), (0.20, 0.15)):  # near the top (row 0 = largest y), and right
        game.place_ball((x, y))
        diff = np.abs(render_gray(game).astype(int) - empty)
        rows, cols = np.indices(diff.shape)
        row, col = (rows * diff).sum() / diff.sum(), (cols * diff).sum() / diff.sum()
        x0, x1, y0, y1 = view  # the disc's centroid is the ball's centre, within a pixel
        assert row + 0.5 == pytest.approx((y1 - y) / (y1 - y0) * 84, abs=0.5)
        assert col + 0.5 == pytest.approx((x - x0) / (x1 - x0) * 84, abs=0.5)
        assert diff.max() > 100  # the ball stands out from the playfield


def test_ball_off_the_table_is_not_drawn(game):
    empty = render_gray(game).copy()
    game.place_ball((0.05, 0.2))
    game.ball.remove()
    assert np.array_equal(render_gray(game), empty)


def test_a_sub_pixel_move_of_the_ball_changes_the_frame(game):
    game.place_ball((0.05, 0.2))
    a = render_gray(game).copy()
    game.place_ball((0.051, 0.2))  # a quarter of a 4 mm pixel
    assert not np.array_equal(a, render_gray(game))


def test_a_raised_flipper_changes_only_its_side_of_the_frame(game):
    rest = render_gray(game).astype(int)
    game.bats["left"].hold_up()
    diff = np.abs(render_gray(game).astype(int) - rest)
    assert diff[:, :42].max() > 50  # left half: the bat moved
    assert diff[:, 42:].max() == 0


def test_background_is_the_static_geometry(game):
    bg = get_renderer(game, flipper_view(game.pf), 84, 84).background()
    row, col = _pixel(flipper_view(game.pf), 84, -0.05, 0.15)  # inside the left slingshot
    assert bg[row, col] != bg[_pixel(flipper_view(game.pf), 84, 0.07, 0.15)]  # open playfield


def test_renderers_are_cached_per_playfield_and_view(game):
    view = flipper_view(game.pf)
    assert get_renderer(game, view, 84, 84) is get_renderer(game, view, 84, 84)
    other = PinballGame("default", seed=1)  # another playfield object: its own renderer
    assert get_renderer(other, view, 84, 84) is not get_renderer(game, view, 84, 84)


def test_rgb_view_shows_the_whole_table_and_the_highlighted_target(game):
    img = render_rgb(game, 200, 440)
    assert img.shape == (440, 200, 3) and img.dtype == np.uint8
    lit = render_rgb(game, 200, 440, highlight="A")
    changed = np.argwhere(np.any(lit != img, axis=2))
    assert len(changed)
    view = table_view(game, 200, 440)
    x0, x1, y0, y1 = view
    # The changed pixels sit on target A.
    cx, cy = game.pf.targets["A"].center
    er, ec = (y1 - cy) / (y1 - y0) * 440, (cx - x0) / (x1 - x0) * 200
    assert np.abs(changed.mean(axis=0) - (er, ec)).max() < 3


def test_table_view_keeps_pixels_square(game):
    x0, x1, y0, y1 = table_view(game, 300, 300)
    assert x1 - x0 == pytest.approx(y1 - y0)
    tb = game.pf.table
    assert x0 < tb.x_min and x1 > tb.x_max and y0 < tb.y_min and y1 > tb.y_max


def test_renderer_refuses_an_empty_image_or_view(game):
    with pytest.raises(ValueError, match="size"):
        Renderer(game, flipper_view(game.pf), 0, 84)
    with pytest.raises(ValueError, match="x1 > x0"):
        Renderer(game, (0.1, 0.0, 0.0, 0.1), 84, 84)
