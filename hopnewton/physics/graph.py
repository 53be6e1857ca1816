"""Capture a step function once as a Warp graph and replay it.

Warp 1.19 captures graphs on CUDA and on the CPU; replay skips Python and launch overhead
(on the CPU about 20x for the hopper's control step). The function must write only into
preallocated arrays and must not read back to the host.
"""

from __future__ import annotations

from collections.abc import Callable

import warp as wp


class CapturedStep:
    """``step()`` runs ``fn`` eagerly ``warmup`` times (kernel compile, solver allocations), then
    captures it and replays the graph from then on. With ``enabled=False`` it always runs eagerly.
    """

    def __init__(self, fn: Callable[[], None], device, enabled: bool = True, warmup: int = 1):
        self.fn = fn
        self.device = wp.get_device(device)
        self.enabled = enabled
        self._warmup_left = warmup
        self.graph = None

    def __call__(self) -> None:
        if not self.enabled:
            self.fn()
        elif self.graph is not None:
            wp.capture_launch(self.graph)
        elif self._warmup_left > 0:
            self._warmup_left -= 1
            self.fn()
        else:
            with wp.ScopedCapture(device=self.device) as capture:
                self.fn()
            self.graph = capture.graph
            wp.capture_launch(self.graph)
