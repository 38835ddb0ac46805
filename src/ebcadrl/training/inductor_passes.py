"""Inductor graph passes for the compiled updates (``algo.compile``).

``UnfuseAddmm`` rewrites every plain ``addmm(bias, x, w)`` of a compiled graph into ``mm(x, w) + bias``,
so that Inductor fuses the bias add into the elementwise kernel that follows anyway (ReLU, its
backward, the bfloat16 cast). On a CPU, oneDNN's ``addmm`` copies the bias into the output and then
accumulates onto it: one more write and read of every ``[rows, width]`` output. Inductor does this
rewrite itself only on GPUs (``should_prefer_unfused_addmm``). What it saves per layer and per update:
docs/performance.md (the diary, commit 4ac2bbf).
"""

from __future__ import annotations

import torch
from torch._guards import detect_fake_mode
from torch._inductor.custom_graph_pass import CustomGraphPass

__all__ = ["UnfuseAddmm"]

_aten = torch.ops.aten


class UnfuseAddmm(CustomGraphPass):
    """Post-grad pass: ``addmm(inp, m1, m2)`` with beta = alpha = 1 becomes ``mm(m1, m2) + inp``.
    Same math; the rounding differs by where the bias is added (after the product, not before)."""

    def __call__(self, graph: torch.fx.Graph) -> None:
        for node in list(graph.nodes):
            if node.op != "call_function" or node.target is not _aten.addmm.default:
                continue
            if node.kwargs or len(node.args) != 3:  # beta or alpha given: leave it
                continue
            inp, m1, m2 = node.args
            with graph.inserting_before(node):
                mm = graph.call_function(_aten.mm.default, (m1, m2))
                add = graph.call_function(_aten.add.Tensor, (mm, inp))
            fake = detect_fake_mode([m1.meta["val"], m2.meta["val"]])
            with fake if fake is not None else torch.no_grad():
                mm.meta["val"] = _aten.mm.default(m1.meta["val"], m2.meta["val"])
            add.meta["val"] = node.meta["val"]
            node.replace_all_uses_with(add)
            graph.erase_node(node)

    def uuid(self) -> str:
        # Part of Inductor's cache key: bump it when the rewrite changes.
        return "ebcadrl.UnfuseAddmm/1"
