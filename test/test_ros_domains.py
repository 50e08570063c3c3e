"""The ROS domain-id pool shared by the ROS tests and the node benchmark."""

import os

from legible_nav.nodes.ros_domains import DOMAIN_POOL, reserve_domain


def test_domain_ids_held_at_once_are_distinct_ids_of_the_pool():
    held = []
    try:
        for _ in range(5):
            held.append(reserve_domain())
        ids = [domain for domain, _ in held]
        assert len(set(ids)) == len(ids)
        assert set(ids) <= set(DOMAIN_POOL)
    finally:
        for _, fd in held:
            os.close(fd)
