"""
The paper's reported results, for the batch summary to show next to ours.

The paper reports its results as figures only: every number here is read off them, so
approximate. The paper has no vIBR and no ACC numbers. They are for its 5 s head-on set (the
summary leaves them out for other episodes).
"""

from __future__ import annotations


# The paper's results, READ OFF THE PAPER'S FIGURES: approximate (about +-10 % on medians,
# +-0.01 m on MinDist). One line per (method, metric), one column per human model, each cell
# median/q1/q3/min/max with '-' where the figure gives nothing readable.
_PAPER_TABLE = """
method metric     ibr                        oc
sfm    robot_pi   1.3/1.1/1.8/0.9/2.8        1.3/1.1/1.8/0.8/3.1
sfm    human_pi   12.6/11.8/13.7/7.5/21.3    14.9/14.1/15.7/10.0/18.8
sfm    robot_d2g  4.07/-/-/4.01/4.19         4.10/-/-/3.92/4.23
sfm    human_d2g  3.51/-/-/3.32/4.67         3.65/-/-/3.46/4.79
sfm    min_dist   1.00/0.96/1.04/0.17/-      1.00/-/-/0.14/-
hj     robot_pi   10.5/5.7/15.0/0.2/28.7     10.3/5.5/14.7/0.15/19.5
hj     human_pi   8.5/7.9/9.1/3.5/12.4       10.3/9.6/10.9/5.5/18.3
hj     robot_d2g  7.2/-/-/6.44/7.82          7.24/-/-/6.45/7.82
hj     human_d2g  3.47/-/-/3.38/3.76         3.58/-/-/3.45/4.26
hj     min_dist   1.31/1.14/1.42/0.94/1.72   1.28/1.00/1.50/0.98/1.70
oc     robot_pi   5.3/4.9/5.8/4.3/17.9       5.9/5.4/6.5/3.2/29.0
oc     human_pi   6.1/5.9/6.3/4.2/33.4       6.3/5.8/6.7/4.0/13.6
oc     robot_d2g  3.32/-/-/3.29/5.04         3.35/-/-/3.28/5.57
oc     human_d2g  3.38/-/-/3.33/6.03         3.38/-/-/3.30/4.33
oc     min_dist   1.00/-/-/0.80/1.08         1.00/-/-/0.98/1.44
ours   robot_pi   5.0/4.75/5.4/4.2/7.9       5.6/5.0/6.1/0.1/7.9
ours   human_pi   5.4/5.2/5.7/4.7/7.4        6.3/5.3/7.6/4.3/18.7
ours   robot_d2g  3.38/-/-/3.32/3.54         3.38/-/-/3.27/3.50
ours   human_d2g  3.36/-/-/3.32/3.46         3.40/-/-/3.28/4.03
ours   min_dist   0.998/-/-/0.97/1.07        1.00/-/-/1.00/1.55
"""


def _parse_paper_table(text: str) -> dict[tuple[str, str], dict[str, tuple]]:
    """Return (human model, method) -> metric -> (median, q1, q3, min, max), None for '-'."""
    header, *lines = text.strip().splitlines()
    humans = header.split()[2:]
    cells: dict[tuple[str, str], dict[str, tuple]] = {}
    for line in lines:
        method, metric, *columns = line.split()
        for human, column in zip(humans, columns):
            cells.setdefault((human, method), {})[metric] = tuple(
                None if value == '-' else float(value) for value in column.split('/'))
    # ordered by human model, then by method as in the table
    return {key: cells[key] for key in sorted(cells, key=lambda key: humans.index(key[0]))}


PAPER: dict[tuple[str, str], dict[str, tuple]] = _parse_paper_table(_PAPER_TABLE)

# Fig. 5a right, IBR human (also read off the figure): method -> (peak mean heading change
# (rad), time of the peak (s)); None where the paper gives no number.
PAPER_HEADING = {'ours': (0.107, 2.3), 'hj': (0.23, 2.8)}
# Fig. 5a left, R = diag(20, 20): markup -> (turning starts (s), peak |dtheta/dt| (rad/s),
# time of the peak (s)), read off the figure.
PAPER_MARKUP = {1.1: (1.1, 0.245, 1.65), 1.0: (1.1, 0.197, 1.6), 0.9: (1.3, 0.138, 2.0)}
# The authors' logged mean planning time per robot step (Julia, JuMP + ECOS), ms.
PAPER_PLANNING_MS = (82.0, 100.0)
