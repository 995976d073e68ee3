"""Open-vocabulary queries on a realistic synthetic kitchen graph: phrasings, parse, spatial words, errors, CLI, R@k."""

import argparse
import json

import numpy as np
import pytest

from artisg.cli import query_cmd
from artisg.cli.query_cmd import run_query
from artisg.errors import ArtisgError, GraphError, InputError
from artisg.features import element_affordance, embed_graph, get_encoder
from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, save_graph
from artisg.query import NodeDescription, evaluate_recall, generate_query_set, parse_query, query_graph, recall_at_k

# Fronts face +y; a viewer stands at y > 0 looking at -y, so world +x is the viewer's left.
FRONT_Y = 0.6
# Retrieval floors on the generated query set (measured: MiniLM 1.00 / 1.00, hashing 0.95 / 1.00).
MIN_R1 = {"minilm": 0.9, "hashing": 0.8}
MIN_R5 = {"minilm": 0.98, "hashing": 0.95}
QUERIES_PER_NODE = 4
STOVE_KNOBS = ("stove_0/knob_0", "stove_0/knob_1", "stove_0/knob_2", "stove_0/knob_3")


def kitchen_graph(seed: int = 0) -> SceneGraph:
    """A kitchen row as the graph builder would leave it: box point clouds, some elements articulated."""
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "synthetic kitchen", "seed": seed})
    for oid, label, x0, x1, z0, z1 in [
        ("refrigerator_0", "refrigerator", 0.0, 0.8, 0.0, 1.8),
        ("cabinet_0", "cabinet", 0.9, 1.5, 0.0, 0.85),
        ("dishwasher_0", "dishwasher", 1.5, 2.1, 0.0, 0.85),
        ("stove_0", "stove", 2.1, 2.8, 0.0, 0.9),
        ("drawer_0", "drawer", 2.8, 3.4, 0.0, 0.85),
        ("cabinet_1", "cabinet", 3.4, 4.0, 0.0, 0.85),
        ("microwave_0", "microwave", 3.45, 3.95, 0.9, 1.2),
        ("wall_cabinet_0", "wall cabinet", 0.9, 1.5, 1.4, 2.0),
    ]:
        g.add_object(ObjectNode(oid, label, points=rng.uniform([x0, 0.0, z0], [x1, FRONT_Y, z1], size=(200, 3))))

    def element(eid, label, x, z, art=None, source="seen"):
        pts = rng.uniform([x - 0.01, FRONT_Y + 0.01, z - 0.03], [x + 0.01, FRONT_Y + 0.04, z + 0.03], size=(20, 3))
        g.add_element(ElementNode(eid, label, eid.split("/")[0], points=pts, articulation=art, source=source))

    def hinge(x):
        return Articulation("revolute", [x, FRONT_Y, 0.5], [0, 0, 1], range=1.5)

    def flip(x0, x1):
        return Articulation("revolute", [(x0 + x1) / 2, FRONT_Y, 0.05], [1, 0, 0], range=1.4)

    element("refrigerator_0/handle_0", "handle", 0.72, 1.1, hinge(0.0))
    element("cabinet_0/handle_0", "handle", 1.42, 0.6)
    element("dishwasher_0/handle_0", "handle", 1.8, 0.78, flip(1.5, 2.1))
    for k, x in enumerate((2.25, 2.4, 2.5, 2.65)):
        turn = Articulation("revolute", [x, FRONT_Y + 0.025, 0.82], [0, 1, 0], range=1.5) if k == 0 else None
        element(f"stove_0/knob_{k}", "knob", x, 0.82, turn)
    element("stove_0/handle_0", "handle", 2.45, 0.7, flip(2.1, 2.8))
    element("drawer_0/handle_0", "handle", 3.1, 0.7, Articulation("prismatic", [3.1, 0.8, 0.7], [0, 1, 0], range=0.4))
    element("drawer_0/handle_1", "handle", 3.1, 0.3)
    element("cabinet_1/knob_0", "knob", 3.48, 0.6, hinge(4.0))
    element("microwave_0/edge_0", "edge", 3.5, 1.05, hinge(3.95), source="interaction")
    element("microwave_0/button_0", "button", 3.9, 0.95)
    element("wall_cabinet_0/handle_0", "handle", 1.2, 1.45)
    return g.validate()


def descriptions(graph):
    """The graph's nodes in plain words: the graph is its own ground truth, and every stove knob turns."""
    out = [NodeDescription(o.id, "object", o.label) for o in graph.objects.values()]
    for e in graph.elements.values():
        p = graph.objects[e.parent_id]
        action = "turn" if (e.label, p.label) == ("knob", "stove") else element_affordance(e, p)
        out.append(NodeDescription(e.id, "element", e.label, p.label, action))
    return out


@pytest.fixture(scope="module", params=["minilm", "hashing"])
def embedded(request):
    enc = get_encoder(request.param)
    g = kitchen_graph()
    embed_graph(g, enc)
    return g, enc


@pytest.fixture(scope="module")
def kitchen_minilm():
    enc = get_encoder("minilm")
    g = kitchen_graph()
    embed_graph(g, enc)
    return g, enc


@pytest.mark.parametrize(
    "text, accepted",
    [
        ("fridge", ("refrigerator_0",)),
        ("the handle of the fridge", ("refrigerator_0/handle_0",)),
        ("open the microwave", ("microwave_0/edge_0",)),
        ("press the microwave button", ("microwave_0/button_0",)),
        ("the lower drawer left of the oven", ("drawer_0", "drawer_0/handle_1")),
        ("oven", ("stove_0",)),
        ("dishwasher", ("dishwasher_0",)),
        ("cooktop knob", STOVE_KNOBS),
        ("open the fridge", ("refrigerator_0/handle_0",)),
        ("the microwave door", ("microwave_0/edge_0",)),
        ("turn on the stove", STOVE_KNOBS),
        ("open the oven", ("stove_0/handle_0",)),
        ("the upper cupboard", ("wall_cabinet_0",)),
        ("the lower drawer handle", ("drawer_0/handle_1",)),
        ("the cabinet left of the oven", ("cabinet_1",)),
        ("the cabinet right of the stove", ("cabinet_0",)),
        ("the cabinet below the microwave", ("cabinet_1",)),
        ("the left stove knob", ("stove_0/knob_3",)),
    ],
)
def test_natural_phrasings_rank_first(kitchen_minilm, text, accepted):
    graph, enc = kitchen_minilm
    results = query_graph(graph, text, enc, top=3)
    assert results[0].id in accepted, [(r.id, round(r.score, 3)) for r in results]


def test_results_are_sorted_and_typed(kitchen_minilm):
    graph, enc = kitchen_minilm
    results = query_graph(graph, "the handle of the fridge", enc, top=50)
    assert len(results) == len(graph.objects) + len(graph.elements)
    assert [r.score for r in results] == sorted((r.score for r in results), reverse=True)
    top = results[0]
    assert (top.kind, top.label, top.parent_id) == ("element", "handle", "refrigerator_0")
    fridge = next(r for r in results if r.id == "refrigerator_0")
    assert fridge.kind == "object" and fridge.parent_id is None


def test_parse():
    labels = ["handle", "knob", "button", "edge"]
    p = parse_query("Please open the lower drawer to the left of the oven!", labels)
    assert (p.intent, p.relation, p.anchor, p.extremes) == ("open", "left_of", "oven", ("lowest",))
    assert p.text == "open the lower drawer" and p.object_term == "drawer"
    p = parse_query("the handles of the fridge", labels)
    assert (p.element_term, p.object_term, p.intent, p.wants_element) == ("handle", "fridge", None, True)
    p = parse_query("press the microwave button", labels)
    assert (p.intent, p.element_term, p.object_term) == ("press", "button", "microwave")
    p = parse_query("the fridge door", labels)
    assert (p.intent, p.element_term, p.object_term) == ("open", None, "fridge")
    p = parse_query("open the door of the fridge", labels)
    assert (p.intent, p.element_term, p.object_term) == ("open", None, "fridge")
    p = parse_query("the chest of drawers handle", labels)
    assert (p.element_term, p.object_term) == ("handle", "chest of drawers")
    p = parse_query("fridge", labels)
    assert (p.intent, p.element_term, p.object_term, p.wants_element) == (None, None, None, False)
    with pytest.raises(InputError, match="non-blank"):
        parse_query("  ", labels)


def test_generated_query_set_recall(embedded):
    graph, enc = embedded
    queries = generate_query_set(descriptions(graph), np.random.default_rng(0), per_node=QUERIES_PER_NODE)
    recall = evaluate_recall(queries, lambda t: [r.id for r in query_graph(graph, t, enc, top=5)])
    assert recall["R@1"] >= MIN_R1[enc.name] and recall["R@5"] >= MIN_R5[enc.name], recall


def test_query_set_is_seeded_and_accepts_every_described_node():
    nodes = descriptions(kitchen_graph())
    a = generate_query_set(nodes, np.random.default_rng(3), per_node=2)
    assert a == generate_query_set(nodes, np.random.default_rng(3), per_node=2)
    assert a != generate_query_set(nodes, np.random.default_rng(4), per_node=2)
    assert all(q.target_id in q.accepted_ids for q in a)
    many = generate_query_set(nodes, np.random.default_rng(0), per_node=100)
    by_text = {q.text: q.accepted_ids for q in many}
    assert by_text["the cabinet handle"] == ("cabinet_0/handle_0",)
    assert by_text["the cupboard"] == ("cabinet_0", "cabinet_1")
    assert by_text["open the microwave"] == ("microwave_0/edge_0",)  # not the button
    assert by_text["press the microwave button"] == ("microwave_0/button_0",)
    assert set(by_text["turn the stove knob"]) == set(STOVE_KNOBS)
    with pytest.raises(InputError, match="unique ids"):
        generate_query_set(nodes + nodes[:1], np.random.default_rng(0))


def test_recall_at_k_math():
    from artisg.query import Query

    qs = [Query("a", "x", ("x",)), Query("b", "y", ("y", "z"))]
    ranked = [["w", "x"], ["z", "w"]]
    assert recall_at_k(ranked, qs, 1) == 0.5 and recall_at_k(ranked, qs, 2) == 1.0


def test_query_errors(kitchen_minilm):
    graph, enc = kitchen_minilm
    with pytest.raises(InputError, match="embedded with encoder 'minilm', not 'hashing'"):
        query_graph(graph, "fridge", get_encoder("hashing"))
    with pytest.raises(InputError, match="top must be"):
        query_graph(graph, "fridge", enc, top=0)
    with pytest.raises(GraphError, match="no open-vocabulary features"):
        query_graph(kitchen_graph(), "fridge", enc)


def _cli(argv):
    parser = argparse.ArgumentParser(prog="artisg")
    query_cmd.add_parser(parser.add_subparsers(dest="verb"))
    args = parser.parse_args(argv)
    return args.run(args)


def test_cli_json_and_table(tmp_path, capsys):
    graph = kitchen_graph()
    embed_graph(graph, get_encoder("hashing"))
    path = save_graph(graph, tmp_path / "kitchen.npz")
    assert _cli(["query", str(path), "the handle of the fridge", "--top", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["results"]) == 2
    first = doc["results"][0]
    assert set(first) == {"id", "kind", "label", "parent", "score"}
    assert (first["id"], first["kind"], first["parent"]) == ("refrigerator_0/handle_0", "element", "refrigerator_0")
    assert _cli(["query", str(path), "fridge"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["rank", "score", "kind", "id", "label", "parent"] and "refrigerator_0" in lines[1]


def test_cli_errors_are_one_line(tmp_path):
    bare = save_graph(kitchen_graph(), tmp_path / "bare.npz")
    with pytest.raises(ArtisgError, match="no open-vocabulary features") as err:
        _cli(["query", str(bare), "fridge"])
    assert "\n" not in str(err.value)
    graph = kitchen_graph()
    embed_graph(graph, get_encoder("hashing"))
    path = save_graph(graph, tmp_path / "kitchen.npz")
    with pytest.raises(InputError, match="embedded with encoder 'hashing', not 'minilm': use --encoder hashing"):
        _cli(["query", str(path), "fridge", "--encoder", "minilm"])
    with pytest.raises(SystemExit):  # argparse refuses it: "argument --top: must be an integer in 1..10000"
        _cli(["query", str(path), "fridge", "--top", "0"])
    with pytest.raises(InputError, match="--top must be >= 1"):  # the Python entry point checks it too
        run_query(path, "fridge", top=0)


@pytest.mark.parametrize(
    "text, accepted",
    [
        ("open the microwave", ("microwave_0/edge_0",)),
        ("press the microwave button", ("microwave_0/button_0",)),
        ("turn on the stove", STOVE_KNOBS),
        ("pull the cabinet knob", ("cabinet_1/knob_0",)),
    ],
)
def test_label_priors_before_any_demonstration(text, accepted):
    graph = kitchen_graph()
    for el in graph.elements.values():
        el.articulation = None
    enc = get_encoder("minilm")
    embed_graph(graph, enc)
    assert query_graph(graph, text, enc, top=1)[0].id in accepted
