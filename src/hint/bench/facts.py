"""What a planner may be told about a HINT-Bench scene (privileged, from the simulator).

``scene_facts`` turns a variant into ``hint.semantics.plan.SceneFacts``: the
sorting inventory, peg-task blocks with their positions in overhead-view
coordinates (x right, y down: the global camera looks straight down with the
far side of the table at the top) and hole shapes, and the peg colours. The
grammar planner needs these for relations ("the block left of the red block")
and for "the matching peg".
"""

from __future__ import annotations

from hint.bench.tasks.base import Variant


def _shape_name(shape: str) -> str:
    return shape.replace("_", " ")  # l_shaped -> "l shaped", the schema's spelling


def scene_facts(variant: Variant):
    from hint.semantics.plan import BlockFacts, SceneFacts

    items, blocks, pegs = [], {}, {}
    for p in variant.placements:
        e = p.entity
        if e.kind == "item":
            items.append(e.attrs["category"].replace("_", " "))
        elif e.kind == "base":
            blocks[e.attrs["colour"]] = BlockFacts(
                position=(float(p.pos[0]), -float(p.pos[1])), holes=(_shape_name(e.attrs["shape"]),)
            )
        elif e.kind == "peg":
            pegs[_shape_name(e.attrs["shape"])] = e.attrs["colour"]
    return SceneFacts(items=tuple(items), blocks=blocks, pegs=pegs)
