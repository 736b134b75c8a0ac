"""Blocked launches: kernels that reduce their per-world sums within a block of threads.

``step.elem_correct``, ``measure.elem_sums`` and ``beam.bond_energy`` run as
(blocks, ``block``) threads with ``block_dim = block`` over one segment
``[lo, hi)`` of their items (``LaunchSize.segments``: the running worlds'
items, a launch per segment). Items (elements or bonds) are stored world by
world, so a block whose first and last items belong to the same world holds
that world's items alone: it sums them with a tile reduction and adds each sum
once; a block that straddles two worlds adds per item (``tuning.block_sums``
says which a device uses).
"""

import warp as wp


@wp.func
def block_item(world_of: wp.array(dtype=wp.int32), world_active: wp.array(dtype=wp.int32), blk: int, lane: int,
               block: int, lo: int, hi: int, block_sums: int):
    """Item ``i = lo + blk block + lane`` of the segment ``[lo, hi)``: its world ``w`` (the block's
    first world past the end), whether it is ``live`` (in range, world running), the block's ``first``
    world and whether the block sums (``one_world``: every thread of the block gets the same answer)."""
    start = lo + blk * block
    i = start + lane
    first = world_of[start]
    one_world = block_sums != 0 and world_of[wp.min(start + block, hi) - 1] == first
    w = first
    live = False
    if i < hi:
        w = world_of[i]
        live = world_active[w] != 0
    return i, w, live, first, one_world


def launch_blocked(kernel, n: int, block: int, device, inputs: list, outputs: list) -> None:
    """Launch ``kernel`` over ``n`` items (of a segment) as (blocks, ``block``) threads with
    ``block_dim = block``."""
    wp.launch(kernel, ((n + block - 1) // block, block), block_dim=block, device=device, inputs=inputs,
              outputs=outputs)
