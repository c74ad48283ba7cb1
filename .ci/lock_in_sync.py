"""dvc.lock against the checkout, without running a stage: on a fresh clone every stage of the embedded default
must differ from its lock entry only by outputs not built yet (`dvc status`: outputs "not in cache", data/ inputs
"deleted"). A changed code dependency, parameter or command means dvc.lock was not rerun and committed
(`bash scripts/run-default.sh`, then commit dvc.lock). Prints what differs; exits 1 if anything does."""

import json
import subprocess
import sys

status = json.loads(subprocess.run([sys.argv[1], "status", "--json"], capture_output=True, text=True,
                                   check=True).stdout)
stale = []
for stage, changes in status.items():
    for change in changes:
        if not isinstance(change, dict):  # "changed command", "always changed"
            stale.append(f"{stage}: {change}")
            continue
        for kind, paths in change.items():
            for path, state in (paths.items() if isinstance(paths, dict) else [(paths, "")]):
                if not (path.startswith("data/") and state in ("not in cache", "deleted")):
                    stale.append(f"{stage}: {kind}: {path}: {state}")
if stale:
    print("dvc.lock is not the checkout's (rerun `bash scripts/run-default.sh` and commit dvc.lock):", *stale,
          sep="\n  ")
    sys.exit(1)
print("dvc.lock: the checkout's code, parameters and commands" + (f" ({len(status)} stages not built yet)"
                                                                   if status else ", every stage built"))
