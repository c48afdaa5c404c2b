"""One fit iteration captured in a CUDA graph (torch ops and Warp launches on one stream).

Capture needs fixed shapes and addresses, so a graph lives for one stroke topology and one
pair-list capacity; the Fitter drops it when either changes. Warp only launches kernels into
the torch-driven capture: every buffer of an iteration is a torch tensor from the graph's
pool (no Warp allocation happens inside an iteration).
"""

from __future__ import annotations

from typing import Callable

import torch

from sandwarp.splat import PairCapacity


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
                output = body()
        finally:
            capacity.capturing = False
        torch.cuda.current_stream(device).wait_stream(side)
        return StepGraph(graph, output)

    def replay(self) -> torch.Tensor:
        self.graph.replay()
        return self.output
