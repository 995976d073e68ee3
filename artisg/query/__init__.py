"""Open-vocabulary queries on the scene graph, and query sets to evaluate them."""

from artisg.query.graph_query import ParsedQuery, QueryResult, graph_encoder_name, parse_query, query_graph
from artisg.query.query_set import NodeDescription, Query, evaluate_recall, generate_query_set, phrasings, recall_at_k

__all__ = [
    "NodeDescription",
    "ParsedQuery",
    "Query",
    "QueryResult",
    "evaluate_recall",
    "generate_query_set",
    "graph_encoder_name",
    "parse_query",
    "phrasings",
    "query_graph",
    "recall_at_k",
]
