"""SimGNN (Bai et al., WSDM 2019) in plain torch: a learned graph similarity in (0, 1).

Architecture (as the paper's section 3.3 uses it):
- node embeddings by three GCN layers of 128, 64 and 32 filters (symmetric normalised
  adjacency with self-loops, ReLU);
- attention pooling to one graph embedding: c = tanh(mean_n(u_n) W), a_n = sigmoid(u_n . c),
  h = sum_n a_n u_n;
- a neural tensor network of 16 slices on the two graph embeddings;
- a 16-bin histogram of the pairwise node-embedding similarities sigmoid(u_i . v_j);
- a second 16-bin histogram of the same similarities over the pairs of vertices that share
  an identity (the robot, goal object k), in counts (ours, not SimGNN's);
- the element-wise difference |h1 - h2| of the two graph embeddings (ours);
- fully connected layers (80 -> 64 -> 32 -> 16 -> 1) and a sigmoid.

The last three depart from SimGNN's head (NTN and histogram only, 32 -> 16 -> 8 -> 4 -> 1).
Neither the tensor network nor the histogram says "these two graphs are the same": identical
graphs with an object-object edge scored as low as 0.54 instead of 1.0, and a fifth to a
third of the error at 5 objects came from identical pairs. |h1 - h2| is zero exactly there,
and the wider head can use it. Trained the same way on the 3-7-object pairs alone (20
epochs, 3e-3), validation MSE went from 3.80e-3 (SimGNN's head) to 2.46e-3 (the wider head)
to 1.59e-3 (with |h1 - h2|), and identical pairs scored 1.000 (docs/results.md, session 27).
The matched histogram is for scenes where most objects are in the goal: both graphs then
hold the same vertices and GED is all in the edges, which vertex k has in one graph and not
in the other. SimGNN's histogram mixes k's comparison with its own goal-k vertex into those
with every other vertex, and pooling loses it; the error at 10 objects grew with the number
of goal objects (session 28).

Node features (what scene-graph vertices carry, `FEATURES` values): is-robot, is-not-in-the-
goal, and a one-hot of the goal identity K (goal objects are numbered 0..MAX_GOALS-1 within
an episode), so that a current vertex and a goal vertex of the same identity look alike;
`batch_arrays` appends the vertex's degree / DEGREE_SCALE and how many of its neighbours carry
each of those features (the robot, not-in-the-goal, goal k; the model's input is
`INPUT_FEATURES` wide): the edge count is half of what GED counts, and the GCN's normalised
sums hide both it and which vertices the edges join. Graphs are padded to a common size in a
batch; masks keep the padding out of every sum.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import torch
from torch import nn

MAX_GOALS = 24
FEATURES = 2 + MAX_GOALS  # per vertex, as `node_features` (and the training cache) store them
DEGREE_SCALE = 4.0
INPUT_FEATURES = 2 * FEATURES + 1  # and the degree, and the neighbours' features summed
BINS = 16
# The features that name a vertex's identity, which two graphs share: is-robot and goal k (not
# "not in the goal", which many vertices carry).
IDENTITY = [0] + list(range(2, FEATURES))
MATCHED_SCALE = 10.0  # matched pairs are at most MAX_GOALS + 1; counts / 10 keep the head's inputs near 1
# What the model card (train/simgnn.py) says the model is: kept beside the model it describes.
ARCHITECTURE = ("SimGNN: GCN 128-64-32, attention pooling, NTN 16 slices, 16-bin pairwise histogram, 16-bin "
                "histogram of the pairs of one identity (counts), |h1 - h2| of the graph embeddings, FC 80-64-32-16-1, "
                "sigmoid (tamp_rearr/graphs/simgnn.py)")
NODE_FEATURES = (f"is-robot, is-not-in-goal, one-hot goal identity ({MAX_GOALS}), degree / {DEGREE_SCALE:g}, and the "
                 f"same {FEATURES} features summed over the vertex's neighbours")


def node_features(graph: nx.Graph) -> tuple[np.ndarray, np.ndarray]:
    """(features N x FEATURES, adjacency N x N) in a fixed node order (robot first)."""
    nodes = sorted(graph.nodes(), key=lambda n: (n != "robot", str(n)))
    x = np.zeros((len(nodes), FEATURES), np.float32)
    for i, n in enumerate(nodes):
        label = graph.nodes[n].get("label", "none")
        if label == "robot":
            x[i, 0] = 1.0
        elif label.startswith("goal:"):
            k = int(label.split(":", 1)[1])
            if k >= MAX_GOALS:
                raise ValueError(f"goal identity {k} beyond the {MAX_GOALS} SimGNN was built for")
            x[i, 2 + k] = 1.0
        else:
            x[i, 1] = 1.0
    index = {n: i for i, n in enumerate(nodes)}
    a = np.zeros((len(nodes), len(nodes)), np.float32)
    for u, v in graph.edges():
        a[index[u], index[v]] = a[index[v], index[u]] = 1.0
    return x, a


def batch_graphs(graphs: list) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Padded (B, N, F) features, (B, N, N) normalised adjacency, (B, N) node mask."""
    return batch_arrays([node_features(g) for g in graphs])


def batch_arrays(encoded: list) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The same from (features, adjacency) arrays, as the training data stores them."""
    n = max(1, max(len(x) for x, _ in encoded))
    X = torch.zeros(len(encoded), n, INPUT_FEATURES)
    A = torch.zeros(len(encoded), n, n)
    M = torch.zeros(len(encoded), n)
    for b, (x, a) in enumerate(encoded):
        k = len(x)
        a = np.asarray(a, dtype=np.float32)
        x = np.asarray(x, dtype=np.float32)
        X[b, :k, :FEATURES] = torch.from_numpy(x)
        X[b, :k, FEATURES] = torch.from_numpy(a.sum(axis=1) / DEGREE_SCALE)
        X[b, :k, FEATURES + 1:] = torch.from_numpy(a @ x)
        a_hat = a + np.eye(k, dtype=np.float32)
        d = 1.0 / np.sqrt(a_hat.sum(axis=1))
        A[b, :k, :k] = torch.from_numpy(a_hat * d[:, None] * d[None, :])
        M[b, :k] = 1.0
    return X, A, M


class GCNLayer(nn.Module):
    def __init__(self, d_in: int, d_out: int):
        super().__init__()
        self.linear = nn.Linear(d_in, d_out)

    def forward(self, x, a_norm, mask):
        return torch.relu(a_norm @ self.linear(x)) * mask[..., None]


class AttentionPooling(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.W = nn.Parameter(torch.empty(d, d))
        nn.init.xavier_uniform_(self.W)

    def forward(self, u, mask):
        count = mask.sum(dim=1, keepdim=True).clamp(min=1.0)
        mean = u.sum(dim=1) / count
        context = torch.tanh(mean @ self.W)
        attention = torch.sigmoid((u * context[:, None, :]).sum(-1)) * mask
        return (attention[..., None] * u).sum(dim=1)


class TensorNetwork(nn.Module):
    def __init__(self, d: int, slices: int = 16):
        super().__init__()
        self.W = nn.Parameter(torch.empty(slices, d, d))
        self.V = nn.Parameter(torch.empty(slices, 2 * d))
        self.b = nn.Parameter(torch.zeros(slices))
        nn.init.xavier_uniform_(self.W)
        nn.init.xavier_uniform_(self.V)

    def forward(self, h1, h2):
        bilinear = torch.einsum("bi,kij,bj->bk", h1, self.W, h2)
        linear = torch.cat([h1, h2], dim=1) @ self.V.T
        return torch.relu(bilinear + linear + self.b)


class SimGNN(nn.Module):
    def __init__(self, filters=(128, 64, 32), slices: int = 16, bins: int = BINS):
        super().__init__()
        dims = (INPUT_FEATURES,) + tuple(filters)
        self.gcn = nn.ModuleList(GCNLayer(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.pool = AttentionPooling(filters[-1])
        self.ntn = TensorNetwork(filters[-1], slices)
        self.bins = bins
        self.head = nn.Sequential(nn.Linear(slices + 2 * bins + filters[-1], 64), nn.ReLU(), nn.Linear(64, 32),
                                  nn.ReLU(), nn.Linear(32, 16), nn.ReLU(), nn.Linear(16, 1))

    def embed(self, x, a, mask):
        for layer in self.gcn:
            x = layer(x, a, mask)
        return x

    def soft_counts(self, sim, pairs):
        """A soft histogram of `sim` (triangular kernels, so it is differentiable and counts
        each pair once) over the node pairs that `pairs` (0 or 1) keeps: (B, bins)."""
        centres = (torch.arange(self.bins, dtype=sim.dtype) + 0.5) / self.bins
        weights = torch.clamp(1.0 - torch.abs(sim[..., None] - centres) * self.bins, min=0.0)
        return (weights * pairs[..., None]).sum(dim=(1, 2))

    def histograms(self, g1, u1, g2, u2):
        """SimGNN's histogram over all node pairs (shares), and the matched one over the pairs
        of one identity (counts / MATCHED_SCALE). Padding is in neither."""
        sim = torch.sigmoid(u1 @ u2.transpose(1, 2))  # (B, N1, N2)
        valid = g1[2][:, :, None] * g2[2][:, None, :]
        hist = self.soft_counts(sim, valid)
        hist = hist / hist.sum(dim=1, keepdim=True).clamp(min=1e-9)
        ids1, ids2 = g1[0][..., IDENTITY], g2[0][..., IDENTITY]
        same = torch.einsum("bif,bjf->bij", ids1, ids2)  # 1 where both are the robot or goal k
        return hist, self.soft_counts(sim, same) / MATCHED_SCALE

    def forward(self, g1, g2):
        """g1, g2: (X, A, M) batches from `batch_graphs`. Returns (B,) similarities."""
        u1, u2 = self.embed(*g1), self.embed(*g2)
        h1, h2 = self.pool(u1, g1[2]), self.pool(u2, g2[2])
        features = torch.cat([self.ntn(h1, h2), *self.histograms(g1, u1, g2, u2), torch.abs(h1 - h2)], dim=1)
        return torch.sigmoid(self.head(features)).squeeze(-1)


class SimGNNSimilarity:
    """A trained SimGNN as the similarity function Algorithm 2 takes."""

    def __init__(self, model: SimGNN):
        self.model = model.eval()

    @torch.no_grad()
    def __call__(self, g1: nx.Graph, g2: nx.Graph) -> float:
        return float(self.model(batch_graphs([g1]), batch_graphs([g2]))[0])

    @torch.no_grad()
    def many(self, pairs: list) -> np.ndarray:
        """Similarities of many (g1, g2) pairs in one batch."""
        if not pairs:
            return np.zeros(0)
        return self.model(batch_graphs([p[0] for p in pairs]), batch_graphs([p[1] for p in pairs])).numpy()


def load_simgnn(path) -> SimGNNSimilarity:
    """Load trained weights; a missing or corrupt file says which file and how to make it."""
    from tamp_rearr.assets.weights import load_weights

    def build(state):
        model = SimGNN()
        model.load_state_dict(state)
        return SimGNNSimilarity(model)

    return load_weights(path, "SimGNN", "tamp-rearr train simgnn", build)
