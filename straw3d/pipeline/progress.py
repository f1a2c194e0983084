"""One tqdm bar per pipeline stage: counts, rate and ETA, on stderr."""

from __future__ import annotations

import sys

from tqdm import tqdm


def stage_bar(stage: str, total: int, unit: str = "berry", enabled: bool = True) -> tqdm:
    return tqdm(total=total, desc=f"{stage:<11}", unit=unit, disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1,
                bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {unit} "
                           "[{elapsed}<{remaining}, {rate_fmt}]{postfix}")
