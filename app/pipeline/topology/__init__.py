"""Layer 1: frame registry -> descriptors -> forward-only mapping -> entry-map localization -> revisits."""

from app.pipeline.topology.localize import Localization, LocalizationParams
from app.pipeline.topology.mapping import MappingParams, Node, NodeMap, build_map, mapping_revisits
from app.pipeline.topology.params import TopologyParams
from app.pipeline.topology.result import TopologyResult, load_descriptors, load_node_map
from app.pipeline.topology.run import TopologyCancelled, map_and_localize, run_topology
from app.pipeline.topology.variants import ADOPTED, VARIANTS, VariantResult, default_cut, relocalize

__all__ = [
    "ADOPTED", "VARIANTS", "Localization", "LocalizationParams", "MappingParams", "Node", "NodeMap",
    "TopologyCancelled", "TopologyParams", "TopologyResult", "VariantResult", "build_map", "default_cut",
    "load_descriptors", "load_node_map", "map_and_localize", "mapping_revisits", "relocalize", "run_topology",
]
