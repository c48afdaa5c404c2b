"""One fit iteration captured in a CUDA graph (torch ops and Warp launches on one stream).

Capture needs fixed shapes and addresses, so a graph lives for one stroke topology and one
pair-list capacity; the Fitter drops it when either changes. Warp is told about the torch-
driven capture (``external=True``) so its temporary allocations become graph allocations.
"""

from __future__ import annotations

from typing import Callable

import torch
import warp as wp

from sandwarp.splat import PairCapacity
from sandwarp.warp_bridge import warp_stream


class StepGraph:
    """A captured iteration: ``replay()`` runs it again and returns its (static) output."""

    def __init__(self, graph: torch.cuda.CUDAGraph, output: torch.Tensor):
        self.graph = graph
        self.output = output

    @staticmethod
    def capture(body: Callable[[], torch.Tensor], capacity: PairCapacity, device: torch.device) -> "StepGraph":
        """Capture ``body`` (which must not read device values on the host) on ``device``."""
        graph = torch.cuda.CUDAGraph()
        side = torch.cuda.Stream(device)
        side.wait_stream(torch.cuda.current_stream(device))
        capacity.capturing = True
        try:
            with torch.cuda.graph(graph, stream=side, capture_error_mode="thread_local"):
                stream = warp_stream(side)
                wp.capture_begin(stream=stream, external=True)
                try:
                    output = body()
                finally:
                    wp.capture_end(stream=stream)
        finally:
            capacity.capturing = False
        torch.cuda.current_stream(device).wait_stream(side)
        return StepGraph(graph, output)

    def replay(self) -> torch.Tensor:
        self.graph.replay()
        return self.output
