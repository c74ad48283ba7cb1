"""`ray` (its command line) with every address it takes kept on 127.0.0.1: `python tests/loopback_ray.py start
--node-ip-address 127.0.0.1 ...` starts a node that listens on the loopback address only (`executors/ray.py:
keep_loopback` says why plain `ray start` does not)."""

import sys

from premover_data.executors.ray import keep_loopback

if __name__ == "__main__":
    keep_loopback()
    from ray.scripts.scripts import main

    sys.argv[0] = "ray"
    main()
