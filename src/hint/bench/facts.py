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
    # sorting items in the reference plan's order, so that the Task Manager asks for them
    # in the order the demonstrations took (the policy learned that order along with the
    # highlight); the placements list them in random order
    rank = {s.object: i for i, s in enumerate(variant.plan)}
    item_placements = [p for p in variant.placements if p.entity.kind == "item"]
    for p in sorted(item_placements, key=lambda p: rank.get(p.entity.name, len(rank))):
        items.append(p.entity.attrs["category"].replace("_", " "))
    for p in variant.placements:
        e = p.entity
        if e.kind == "base":
            blocks[e.attrs["colour"]] = BlockFacts(
                position=(float(p.pos[0]), -float(p.pos[1])), holes=(_shape_name(e.attrs["shape"]),)
            )
        elif e.kind == "peg":
            pegs[_shape_name(e.attrs["shape"])] = e.attrs["colour"]
    return SceneFacts(items=tuple(items), blocks=blocks, pegs=pegs)
