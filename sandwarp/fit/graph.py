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
    """A captured iteration: ``replay()`` runs it again (on the current stream) and returns its
    (static) output."""

    def __init__(self, graph: torch.cuda.CUDAGraph, output: torch.Tensor):
        self.graph = graph
        self.output = output

    @staticmethod
    def warm_up(body: Callable[[], torch.Tensor], capacity: PairCapacity,
                stream: torch.cuda.Stream) -> torch.Tensor:
        """Run ``body`` eagerly on the capture ``stream`` and size the pair list from its count.

        torch's recipe for capturing a training step: the warm-up runs on the capture stream,
        so lazily created state and autograd's accumulators belong to it.
        """
        current = torch.cuda.current_stream(stream.device)
        stream.wait_stream(current)
        with torch.cuda.stream(stream):
            output = body()
            capacity.grow_for(int(capacity.last_total.item()), stream.device)
        current.wait_stream(stream)
        return output

    @staticmethod
    def capture(body: Callable[[], torch.Tensor], capacity: PairCapacity,
                stream: torch.cuda.Stream) -> "StepGraph":
        """Capture ``body`` (which must not read device values on the host) on ``stream``."""
        current = torch.cuda.current_stream(stream.device)
        stream.wait_stream(current)
        graph = torch.cuda.CUDAGraph()
        capacity.capturing = True
        try:
            with torch.cuda.graph(graph, stream=stream, capture_error_mode="thread_local"):
                output = body()
        finally:
            capacity.capturing = False
            current.wait_stream(stream)
        return StepGraph(graph, output)

    def replay(self) -> torch.Tensor:
        self.graph.replay()
        return self.output
