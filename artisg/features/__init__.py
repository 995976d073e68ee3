"""Open-vocabulary node features: text/image encoders (offline MiniLM, hashing) and the node text recipes."""

from artisg.features.node_text import (
    NodeCrops,
    aggregate_features,
    element_affordance,
    element_motion,
    element_text,
    embed_graph,
    node_texts,
    object_text,
)
from artisg.features.text_encoder import (
    DEFAULT_ENCODER,
    ENCODERS,
    EncoderUnavailableError,
    HashingEncoder,
    ImageEncoder,
    MiniLMEncoder,
    TextEncoder,
    get_encoder,
)

__all__ = [
    "DEFAULT_ENCODER",
    "ENCODERS",
    "EncoderUnavailableError",
    "HashingEncoder",
    "ImageEncoder",
    "MiniLMEncoder",
    "NodeCrops",
    "TextEncoder",
    "aggregate_features",
    "element_affordance",
    "element_motion",
    "element_text",
    "embed_graph",
    "get_encoder",
    "node_texts",
    "object_text",
]
