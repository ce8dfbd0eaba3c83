"""Encoders: pure, jit-compiled functions from genomes to robot morphologies (docs/paper.md §3, §5).

``decode(genome)`` runs the whole pipeline for one genome; the building blocks are public so
that other JAX code can call them: voxelisation (superquadrics, chassis CPPN), connectivity to
the head, surface and normals, component typing, manufacturability, descriptors.
"""

from sqevo.encoders.chassis import (
    connected_to_head,
    superquadric_field,
    voxelise_cppn,
    voxelise_superquadrics,
)
from sqevo.encoders.components import (
    TYPE_EDGES,
    Placement,
    chassis_collisions,
    component_types,
    place_components,
    surface_and_normals,
    type_from_output,
)
from sqevo.encoders.grid import (
    CASTOR,
    CHASSIS,
    EMPTY,
    LIMB,
    SENSOR,
    WHEEL,
    cppn_inputs,
    head_mask,
    metric_centres,
    normalised_centres,
)
from sqevo.encoders.morphology import (
    DESCRIPTORS,
    Morphology,
    batch_decoder,
    chassis_of,
    decode,
    decode_in_chunks,
    descriptors,
)

__all__ = [
    "CASTOR",
    "CHASSIS",
    "DESCRIPTORS",
    "EMPTY",
    "LIMB",
    "Morphology",
    "Placement",
    "SENSOR",
    "TYPE_EDGES",
    "WHEEL",
    "batch_decoder",
    "chassis_collisions",
    "chassis_of",
    "component_types",
    "connected_to_head",
    "cppn_inputs",
    "decode",
    "decode_in_chunks",
    "descriptors",
    "head_mask",
    "metric_centres",
    "normalised_centres",
    "place_components",
    "superquadric_field",
    "surface_and_normals",
    "type_from_output",
    "voxelise_cppn",
    "voxelise_superquadrics",
]
