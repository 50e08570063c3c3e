"""
The paper's reported results, for the batch summary to show next to ours.

The paper reports its results as figures only: every number here is read off them, so
approximate. The paper has no vIBR and no ACC numbers. They are for its 5 s head-on set (the
summary leaves them out for other episodes).
"""

from __future__ import annotations


# The paper's results, READ OFF THE PAPER'S FIGURES: approximate (about +-10 % on medians,
# +-0.01 m on MinDist). Each entry is (median, q1, q3, min, max), None where the figure gives
# nothing readable. Keys: (human model, method) -> metric -> value.
PAPER: dict[tuple[str, str], dict[str, tuple]] = {
    ('ibr', 'sfm'): {'robot_pi': (1.3, 1.1, 1.8, 0.9, 2.8),
                     'human_pi': (12.6, 11.8, 13.7, 7.5, 21.3),
                     'robot_d2g': (4.07, None, None, 4.01, 4.19),
                     'human_d2g': (3.51, None, None, 3.32, 4.67),
                     'min_dist': (1.00, 0.96, 1.04, 0.17, None)},
    ('ibr', 'hj'): {'robot_pi': (10.5, 5.7, 15.0, 0.2, 28.7),
                    'human_pi': (8.5, 7.9, 9.1, 3.5, 12.4),
                    'robot_d2g': (7.2, None, None, 6.44, 7.82),
                    'human_d2g': (3.47, None, None, 3.38, 3.76),
                    'min_dist': (1.31, 1.14, 1.42, 0.94, 1.72)},
    ('ibr', 'oc'): {'robot_pi': (5.3, 4.9, 5.8, 4.3, 17.9),
                    'human_pi': (6.1, 5.9, 6.3, 4.2, 33.4),
                    'robot_d2g': (3.32, None, None, 3.29, 5.04),
                    'human_d2g': (3.38, None, None, 3.33, 6.03),
                    'min_dist': (1.00, None, None, 0.80, 1.08)},
    ('ibr', 'ours'): {'robot_pi': (5.0, 4.75, 5.4, 4.2, 7.9),
                      'human_pi': (5.4, 5.2, 5.7, 4.7, 7.4),
                      'robot_d2g': (3.38, None, None, 3.32, 3.54),
                      'human_d2g': (3.36, None, None, 3.32, 3.46),
                      'min_dist': (0.998, None, None, 0.97, 1.07)},
    ('oc', 'sfm'): {'robot_pi': (1.3, 1.1, 1.8, 0.8, 3.1),
                    'human_pi': (14.9, 14.1, 15.7, 10.0, 18.8),
                    'robot_d2g': (4.10, None, None, 3.92, 4.23),
                    'human_d2g': (3.65, None, None, 3.46, 4.79),
                    'min_dist': (1.00, None, None, 0.14, None)},
    ('oc', 'hj'): {'robot_pi': (10.3, 5.5, 14.7, 0.15, 19.5),
                   'human_pi': (10.3, 9.6, 10.9, 5.5, 18.3),
                   'robot_d2g': (7.24, None, None, 6.45, 7.82),
                   'human_d2g': (3.58, None, None, 3.45, 4.26),
                   'min_dist': (1.28, 1.00, 1.50, 0.98, 1.70)},
    ('oc', 'oc'): {'robot_pi': (5.9, 5.4, 6.5, 3.2, 29.0),
                   'human_pi': (6.3, 5.8, 6.7, 4.0, 13.6),
                   'robot_d2g': (3.35, None, None, 3.28, 5.57),
                   'human_d2g': (3.38, None, None, 3.30, 4.33),
                   'min_dist': (1.00, None, None, 0.98, 1.44)},
    ('oc', 'ours'): {'robot_pi': (5.6, 5.0, 6.1, 0.1, 7.9),
                     'human_pi': (6.3, 5.3, 7.6, 4.3, 18.7),
                     'robot_d2g': (3.38, None, None, 3.27, 3.50),
                     'human_d2g': (3.40, None, None, 3.28, 4.03),
                     'min_dist': (1.00, None, None, 1.00, 1.55)},
}
# Fig. 5a right, IBR human (also read off the figure): method -> (peak mean heading change
# (rad), time of the peak (s)); None where the paper gives no number.
PAPER_HEADING = {'ours': (0.107, 2.3), 'hj': (0.23, 2.8)}
# Fig. 5a left, R = diag(20, 20): markup -> (turning starts (s), peak |dtheta/dt| (rad/s),
# time of the peak (s)), read off the figure.
PAPER_MARKUP = {1.1: (1.1, 0.245, 1.65), 1.0: (1.1, 0.197, 1.6), 0.9: (1.3, 0.138, 2.0)}
# The authors' logged mean planning time per robot step (Julia, JuMP + ECOS), ms.
PAPER_PLANNING_MS = (82.0, 100.0)
