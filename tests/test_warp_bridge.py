"""The zero-copy launch views of the torch bridge."""

import gc
import weakref

import torch

from sandwarp.warp_bridge import warp_view


def test_a_view_keeps_its_tensor_alive(device):
    """A view of a temporary (``warp_view(x.contiguous())``) must not let its memory be freed."""
    temporary = torch.arange(6, dtype=torch.float32, device=device).reshape(3, 2).t().contiguous()
    alive = weakref.ref(temporary)
    view = warp_view(temporary)
    del temporary
    gc.collect()
    assert alive() is not None and view.data == alive().data_ptr()
    del view
    gc.collect()
    assert alive() is None
