"""Fan a benchmark out to a cluster: one `codrift train` command per (task, seed).

Each command is a complete, independent run (a run is a function of its resolved config), so a job
array can execute line i of the file, e.g. with Slurm:
`codrift sweep --suite ogbench --seeds 0-7 > jobs.txt; sbatch --array=1-$(wc -l < jobs.txt) run.sh` where
run.sh does `eval "$(sed -n ${SLURM_ARRAY_TASK_ID}p jobs.txt)"`. Rerunning a line resumes that run.
"""

from __future__ import annotations

import shlex

from codrift.tasks import list_tasks


def parse_seeds(text: str) -> list[int]:
    """'0-7' -> [0..7]; '0,3,5' -> [0, 3, 5]; combinations such as '0-3,8' work too."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                low, high = (int(x) for x in part.split("-"))
                if high < low:
                    raise ValueError
                seeds += range(low, high + 1)
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"bad seed list {text!r}: use e.g. '0-7' or '0,1,2'") from None
    if not seeds:
        raise ValueError(f"bad seed list {text!r}: no seed in it")
    return seeds


def sweep_commands(suite: str | None, setting: str, seeds: list[int], agent: str, extra: list[str],
                   task_names: list[str] | None = None) -> list[str]:
    tasks = list_tasks(suite, setting, include_extra=suite is not None or task_names is not None)
    if task_names:
        known = {t.name for t in tasks}
        missing = [n for n in task_names if n not in known]
        if missing:
            raise ValueError(f"task(s) {missing} are not registered for suite={suite} setting={setting}; "
                             "see `codrift tasks`")
        tasks = [t for t in tasks if t.name in task_names]
    if not tasks:
        raise ValueError(f"no registered task for suite={suite!r} setting={setting!r}; see `codrift tasks`")
    commands = []
    for task in tasks:
        for seed in seeds:
            words = ["codrift", "train", "--task", task.name, "--agent", agent, "--seed", str(seed), "--no-progress"]
            if setting != "offline":
                words += ["--setting", setting]
            commands.append(shlex.join(words + extra))
    return commands
