"""SimGNN: invariances, learning, and the shipped weights."""

import networkx as nx
import numpy as np
import pytest
import torch

from tamp_rearr.errors import AssetError
from tamp_rearr.graphs.ged import identity_ged, similarity_from_ged
from tamp_rearr.graphs.sequencing import MODELS, make_similarity
from tamp_rearr.graphs.simgnn import SimGNN, SimGNNSimilarity, batch_graphs, load_simgnn

SHIPPED = MODELS / "simgnn.pt"
needs_weights = pytest.mark.skipif(not SHIPPED.is_file(), reason=f"{SHIPPED} not trained yet")


def scene(n_goal: int, n_none: int, edges, seed=0) -> nx.Graph:
    g = nx.Graph()
    g.add_node("robot", label="robot")
    for k in range(n_goal):
        g.add_node(f"t{k}", label=f"goal:{k}")
    for k in range(n_none):
        g.add_node(f"n{k}", label="none")
    g.add_edges_from(edges)
    return g


def chain(nodes):
    return list(zip(nodes[:-1], nodes[1:]))


def test_node_order_does_not_change_the_score():
    torch.manual_seed(0)
    sim = SimGNNSimilarity(SimGNN())
    g = scene(3, 2, chain(["robot", "n0", "t0", "t1", "n1", "t2"]))
    goal = scene(3, 0, [("robot", "t0"), ("robot", "t1"), ("t1", "t2")])
    shuffled = nx.Graph()
    nodes = list(g.nodes(data=True))
    for n, d in reversed(nodes):
        shuffled.add_node(n, **d)
    shuffled.add_edges_from(reversed(list(g.edges())))
    renamed = nx.relabel_nodes(g, {n: f"x{i}" for i, n in enumerate(g.nodes()) if n != "robot"})
    assert sim(g, goal) == pytest.approx(sim(shuffled, goal), abs=1e-6)
    assert sim(g, goal) == pytest.approx(sim(renamed, goal), abs=1e-6)


def test_a_short_training_run_lowers_the_loss():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    goal = scene(4, 0, [("robot", "t0"), ("t0", "t1"), ("robot", "t2"), ("t2", "t3")])
    pairs = []
    for _ in range(64):
        n_none = int(rng.integers(0, 5))
        g = scene(4, n_none, [])
        nodes = list(g.nodes())
        for _ in range(int(rng.integers(2, 8))):
            a, b = rng.choice(len(nodes), 2, replace=False)
            g.add_edge(nodes[a], nodes[b])
        pairs.append((g, similarity_from_ged(identity_ged(g, goal), len(g), len(goal))))
    model = SimGNN()
    optim = torch.optim.Adam(model.parameters(), lr=3e-3)
    g1 = batch_graphs([p[0] for p in pairs])
    g2 = batch_graphs([goal] * len(pairs))
    y = torch.tensor([p[1] for p in pairs], dtype=torch.float32)

    def loss():
        return torch.nn.functional.binary_cross_entropy(model(g1, g2).clamp(1e-6, 1 - 1e-6), y)

    def mse():
        with torch.no_grad():
            return float(((model(g1, g2) - y) ** 2).mean())

    before, before_mse = loss().item(), mse()
    for _ in range(200):
        optim.zero_grad()
        value = loss()
        value.backward()
        optim.step()
    # Cross-entropy against soft labels has a floor (their entropy); the error itself falls.
    assert loss().item() < before and mse() < 0.5 * before_mse


def test_missing_weights_name_the_file_and_the_command(tmp_path):
    with pytest.raises(AssetError) as info:
        load_simgnn(tmp_path / "simgnn.pt")
    assert "simgnn.pt" in str(info.value) and "tamp-rearr train simgnn" in str(info.value)
    (tmp_path / "simgnn.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(AssetError, match="cannot load"):
        load_simgnn(tmp_path / "simgnn.pt")


@needs_weights
def test_shipped_weights_score_identical_graphs_above_different_ones():
    sim = make_similarity("simgnn")
    goal = scene(4, 0, [("robot", "t0"), ("t0", "t1"), ("robot", "t2"), ("t2", "t3")])
    cluttered = scene(4, 5, chain(["robot", "n0", "n1", "t0", "n2", "t1", "n3", "t2", "n4", "t3"]))
    assert sim(goal, goal.copy()) > sim(cluttered, goal) + 0.1
    assert 0.0 < sim(cluttered, goal) < 1.0


def test_a_checkpoint_of_another_run_is_not_resumed(tmp_path):
    from tamp_rearr.errors import TrainingError
    from tamp_rearr.train.simgnn import TrainConfig, train

    ckpt = tmp_path / "simgnn_checkpoint.pt"
    torch.save({"config": {"lr": 1e-2, "epochs": 30}}, ckpt)
    cfg = TrainConfig(lr=3e-3, epochs=30, checkpoint=str(ckpt), cache_dir=str(tmp_path / "cache"),
                      out=str(tmp_path / "simgnn.pt"))
    with pytest.raises(TrainingError) as info:
        train(cfg, log=lambda line: None)
    assert str(ckpt) in str(info.value) and "lr: 0.01 there, 0.003 here" in str(info.value)
    assert not (tmp_path / "cache").exists()  # refused before any data was made
    assert TrainConfig(out="runs/x.pt").checkpoint_path() != TrainConfig(out="runs/y.pt").checkpoint_path()
    # The same run's settings, but written by an earlier SimGNN (other layer sizes): refused, not a torch trace.
    cfg = TrainConfig(checkpoint=str(ckpt), cache_dir=str(tmp_path / "cache"), out=str(tmp_path / "simgnn.pt"))
    old = {k: v for k, v in SimGNN().state_dict().items()}
    old["head.0.weight"] = torch.zeros(64, 64)
    torch.save({"config": {"lr": cfg.lr, "epochs": cfg.epochs}, "model": old}, ckpt)
    with pytest.raises(TrainingError, match="another version of SimGNN") as info:
        train(cfg, log=lambda line: None)
    assert str(ckpt) in str(info.value)
    assert not (tmp_path / "cache").exists()


@needs_weights
def test_shipped_weights_know_a_goal_reached_that_has_a_blocked_object():
    """A scene exactly like its goal, with an object reached only through another, is the goal:
    SimGNN's own head scored such pairs as low as 0.54 (session 27), and the first one here
    0.91; the |h1 - h2| head 1.0. One edge more (GED 1) is further from it."""
    sim = make_similarity("simgnn")
    goals_and_an_edge_more = (
        (scene(2, 0, [("robot", "t1"), ("t1", "t0")]), ("robot", "t0")),
        (scene(3, 0, [("robot", "t0"), ("robot", "t1"), ("t0", "t2")]), ("robot", "t2")),
        (scene(4, 0, [("robot", "t1"), ("robot", "t2"), ("robot", "t3"), ("t0", "t2")]), ("robot", "t0")),
    )
    for goal, extra in goals_and_an_edge_more:
        exact = sim(goal.copy(), goal)
        assert exact > 0.95
        one_more = goal.copy()
        one_more.add_edge(*extra)
        assert identity_ged(one_more, goal) == 1
        assert exact > sim(one_more, goal) + 0.05


def test_training_batches_cover_every_pair_once_and_pad_only_to_their_size_class():
    """A batch holds one size class, so a 3-object pair is not padded to a 20-object graph's
    size; an epoch still sees every pair exactly once."""
    from tamp_rearr.graphs.simgnn import node_features
    from tamp_rearr.train.simgnn import _batches
    from tamp_rearr.train.simgnn_data import SIZES

    pairs = []
    for i, n_objects in enumerate([3, 5, 9, 12, 15, 20] * 7):
        g = scene(min(n_objects - 1, 8), 1, [("robot", "t0")])
        g.add_nodes_from((f"pad{k}", {"label": "none"}) for k in range(n_objects - len(g) + 1))
        x, a = node_features(g)
        pairs.append((x, a, x, a, i / 100.0, n_objects, i))
    seen = []
    for g1, g2, y, w in _batches(pairs, 4, np.random.default_rng(0)):
        sizes = {pairs[round(v * 100)][5] for v in y.tolist()}
        assert len({next(k for k, (lo, hi) in enumerate(SIZES) if lo <= s <= hi) for s in sizes}) == 1
        assert g1[0].shape[1] == max(s + 1 for s in sizes)  # padded to the batch's own largest graph
        seen.extend(round(v * 100) for v in y.tolist())
    assert sorted(seen) == list(range(len(pairs)))
