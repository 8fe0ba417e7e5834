"""The network part of a config: the encoder, how an instruction is fused, the memory, the MLP.

Every network of :mod:`advantage.nets` is built from this part alone (never from an algorithm's
config), and a user's encoder class receives it: ``Cls(observation_space, net)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from advantage.core.parts import hp
from advantage.errors import UsageError

BUILT_IN = ("mlp", "nature_cnn", "impala_cnn", "board_cnn")  # the encoders of advantage.nets.encoders
FUSIONS = ("concat", "gated_attention", "film")
GRID_EMBEDDINGS = ("bow", "onehot")
MEMORY_KINDS = ("none", "lstm", "gru", "transformer")
TRANSFORMER_DEFAULTS = {"memory_context": 32, "memory_layers": 1, "memory_heads": 4}
MAX_WIDTH = 1 << 16


@dataclass
class NetPart:
    """The network: encoder (one per observation kind), fusion, memory, MLP towers."""

    hidden_sizes: tuple[int, ...] = hp((64, 64), "hidden layer widths of each MLP (actor, critic, Q-network)")
    activation: str = hp("tanh", "tanh | relu")
    layer_norm: bool = hp(
        False,
        "a LayerNorm on each MLP's input and after each hidden layer, with a learned gain and bias "
        "(the MAPPO paper's networks)",
    )
    ortho_init: bool = hp(
        True,
        "orthogonal init, gains √2 hidden, 0.01 policy head, 1 value head (SAC, TD3, DDPG: the "
        "encoder's layers only)",
    )
    encoder: str = hp(
        "auto",
        "auto | mlp | nature_cnn | impala_cnn | board_cnn (3x3 convolutions over a board's planes, "
        "a Box of shape [H, W, C] that is no uint8 image: connect four's), or package.module:Class, your "
        "nn.Module (built with the observation space and this network part, returning features [B, F])",
    )
    share_encoder: bool = hp(True, "one encoder for actor and critic (Atari convention) rather than one each")
    discrete_embedding: int = hp(
        0, "Discrete observations: 0 one-hot, else a learned embedding of this width"
    )
    vector_embedding: int = hp(
        0,
        "Dict observations: each vector leaf through a linear + ReLU layer of this width first "
        "(Wijmans et al.'s 32 for the goal); 0 as it is",
    )
    text_hidden: int = hp(64, "width of the token embedding and of the GRU that read Text observations")
    fusion: str = hp(
        "concat",
        "how an instruction (text observation) meets the image or grid: concat (features side by "
        "side) | gated_attention (σ(W e + b) gates the conv channels, Chaplot et al. 2018) | film "
        "(γ(e)·x + β(e) per channel, Perez et al. 2018)",
    )
    grid_embedding: str = hp(
        "bow",
        "grid observations (BabyAI's cells of object, colour, state codes): bow, a learned vector "
        "per code summed per cell (BabyAI 1.1) | onehot planes; then 3×3 convolutions",
    )
    grid_channels: int = hp(64, "channels of the grid encoder's convolutions (its features: one per channel)")
    memory: str = hp(
        "none",
        "none | lstm | gru | transformer: a memory between the encoder and the MLP (resets at "
        "episode starts)",
    )
    memory_size: int = hp(128, "width H of the memory's hidden state (the transformer's model width)")
    memory_context: int = hp(
        TRANSFORMER_DEFAULTS["memory_context"],
        "memory=transformer: W, the past steps each step attends to (its key-value cache)",
    )
    memory_layers: int = hp(
        TRANSFORMER_DEFAULTS["memory_layers"], "memory=transformer: causal self-attention blocks"
    )
    memory_heads: int = hp(
        TRANSFORMER_DEFAULTS["memory_heads"], "memory=transformer: attention heads (they divide memory_size)"
    )

    def __post_init__(self) -> None:
        """UsageError for a setting no network could be built with."""
        if self.hidden_sizes and min(self.hidden_sizes) < 1:
            widths = list(self.hidden_sizes)
            raise UsageError(
                f"hidden_sizes must be positive widths, e.g. [64, 64] ([] for linear heads), got {widths}"
            )
        if self.activation not in ("tanh", "relu"):
            raise UsageError(f"activation must be tanh or relu, got '{self.activation}'")
        if self.encoder not in ("auto", *BUILT_IN) and not is_class_path(self.encoder):
            raise UsageError(
                f"encoder must be auto, {', '.join(BUILT_IN)} or package.module:Class, got '{self.encoder}'"
            )
        for field in ("discrete_embedding", "vector_embedding", "text_hidden", "grid_channels"):
            width = getattr(self, field)
            least = int(field not in ("discrete_embedding", "vector_embedding"))
            if not least <= width <= MAX_WIDTH:
                raise UsageError(f"{field} must be a width from {least} to {MAX_WIDTH}, got {width}")
        if self.fusion not in FUSIONS:
            raise UsageError(f"fusion must be one of {', '.join(FUSIONS)}, got '{self.fusion}'")
        if self.grid_embedding not in GRID_EMBEDDINGS:
            raise UsageError(
                f"grid_embedding must be one of {', '.join(GRID_EMBEDDINGS)}, got '{self.grid_embedding}'"
            )
        if self.memory not in MEMORY_KINDS:
            raise UsageError(f"memory must be one of {', '.join(MEMORY_KINDS)}, got '{self.memory}'")
        if not 1 <= self.memory_size <= MAX_WIDTH:
            raise UsageError(f"memory_size must be a width from 1 to {MAX_WIDTH}, got {self.memory_size}")
        self._check_transformer()

    def _check_transformer(self) -> None:
        """UsageError for transformer fields out of range, or set for a memory that is not one."""
        changed = [k for k, v in TRANSFORMER_DEFAULTS.items() if getattr(self, k) != v]
        if self.memory != "transformer":
            if changed:
                raise UsageError(
                    f"{', '.join(changed)} shape memory=transformer, and this run's memory is {self.memory}: "
                    "leave them at their defaults or set memory=transformer"
                )
            return
        if self.memory_context < 1 or self.memory_layers < 1 or self.memory_heads < 1:
            raise UsageError(
                "memory_context, memory_layers and memory_heads must be at least 1, got "
                f"{self.memory_context}, {self.memory_layers} and {self.memory_heads}"
            )
        if self.memory_size % self.memory_heads:
            raise UsageError(
                f"memory_heads ({self.memory_heads}) must divide memory_size ({self.memory_size}) "
                "into equal heads"
            )


def is_class_path(name: str) -> bool:
    """Whether ``name`` has the form package.module:Class."""
    module, sep, cls = name.partition(":")
    return bool(sep) and all(p.isidentifier() for p in module.split(".")) and cls.isidentifier()
