"""The viewer's settings, keyboard and shown area (nodes/viewer_settings.py), without ROS."""

from legible_nav.nodes.viewer_settings import ViewerSettings
import numpy as np
import pytest


def settings(**changes) -> ViewerSettings:
    """Return the viewer's default settings with changes."""
    values = {'human_ids': ('human',), 'teleop_human': 'human', 'frame_id': 'odom',
              'headless': True, 'frames_dir': '', 'frame_rate': 10.0, 'max_frames': 0,
              'exit_after_frames': False, 'view': [0.0, 0.0, 0.0, 0.0], 'agent_radius': 0.5,
              'speed_step': 0.1, 'turn_step': 0.2, 'max_speed': 1.5, 'max_turn': 1.0}
    return ViewerSettings(**{**values, **changes})


def test_an_all_zero_view_means_fit_and_a_given_one_is_kept():
    assert settings().view is None
    assert settings(view=[-1.0, 11.0, -3.0, 3.0]).view == (-1.0, 11.0, -3.0, 3.0)


@pytest.mark.parametrize('view', [[1.0, 0.0, -3.0, 3.0], [0.0, 1.0, 3.0, 3.0], [1.0, 2.0]])
def test_a_view_that_is_not_an_area_is_refused(view):
    with pytest.raises(ValueError, match=r'^parameter view = \[.*\] must be \[xmin, xmax, ymin, '
                                         r'ymax\] with xmin < xmax and ymin < ymax'):
        settings(view=view)


def test_keys_step_the_command_and_stop_it_within_the_limits():
    keys = settings(speed_step=0.25, max_speed=0.6, max_turn=0.3)
    command = (0.0, 0.0)
    seen = []
    for key in ('up', 'W', 'up', 'left', 'a', 'd', 'right', 'right', 'down', 'space'):
        command = keys.command_after(command, key)
        seen.append(command)
    assert seen == [(0.25, 0.0), (0.5, 0.0), (0.6, 0.0), (0.6, 0.2), (0.6, 0.3), (0.6, 0.1),
                    (0.6, -0.1), (0.6, -0.3), (0.35, -0.3), (0.0, 0.0)]
    assert keys.command_after((0.05, 0.0), 's') == (0.0, 0.0)     # never backwards
    assert keys.command_after((0.5, 0.2), 'q') is None            # not a driving key


def test_a_given_view_is_shown_whatever_the_agents():
    assert settings(view=[-1.0, 11.0, -3.0, 3.0]).shown_area([np.array([50.0, 50.0])]) == \
        [-1.0, 11.0, -3.0, 3.0]


def test_the_fitted_area_holds_every_known_point_with_a_margin_and_a_minimum_size():
    fit = settings()
    assert fit.shown_area([None, None]) == [-1.0, 11.0, -3.0, 3.0]
    x0, x1, y0, y1 = fit.shown_area([np.array([0.0, 0.0, 0.0, 0.5]), None,
                                     np.array([20.0, 1.0, 3.1, 0.5]), np.array([10.0, -2.0])])
    assert x0 <= -1.5 and x1 >= 21.5 and y0 <= -3.5 and y1 >= 2.5
    assert (x1 - x0) * 9 / 16 == pytest.approx(y1 - y0)
    x0, x1, y0, y1 = fit.shown_area([np.array([3.0, 1.0])])
    assert (x0 + x1) / 2 == 3.0 and (y0 + y1) / 2 == 1.0
    assert x1 - x0 == 6.0 and y1 - y0 == 4.0
