"""Network sizes and options, stored in every checkpoint as a plain dict."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from farmroute.plan.objective import Objective

OBJECTIVE_INDEX = {o.value: o.position for o in Objective}  # the objective one-hot's columns
N_CONTEXT = 6  # decoder context features, see env.EDVRPEnv.observe
RESOURCE_CONTEXT = 2  # with ``resource_context``: the tank left and the day left
ALL = "all"  # training objective: one network conditioned on the objective, batches cycling through the three


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of JPDS-NN (defaults chosen for CPU training, docs/JPDS-NN.md; the paper ran 8 layers)."""

    d_model: int = 64
    n_heads: int = 4
    n_layers: int = 3  # graph-transformer layers (paper: 8, authors' pretrained encoder: 6)
    ffn_dim: int = 256
    vehicle_layers: int = 2

    edge_dim: int = 8  # per-edge feature that enters every graph layer (factorised)
    clip_c: float = 10.0  # pointer logits C·tanh(·)
    dropout: float = 0.0
    local_hidden: int = 16  # the leg-distance term of the pointer
    objective_conditioned: bool = False  # one network for all objectives (objective embedding)
    resource_context: bool = False  # the decoder reads the tank left and the day left (tanks, shifts)

    def __post_init__(self):
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} is not a multiple of n_heads {self.n_heads}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("int",) and (not isinstance(v, int) or v <= 0):
                raise ValueError(f"model config: {f.name} must be a positive integer, got {v!r}")

    @property
    def n_context(self) -> int:
        """The context features the decoder and the critic read (the environment gives all)."""
        return N_CONTEXT + (RESOURCE_CONTEXT if self.resource_context else 0)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise ValueError(f"model config: unknown key(s) {', '.join(unknown)}")
        return cls(**doc)
