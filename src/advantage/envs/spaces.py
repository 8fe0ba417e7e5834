"""The observation spaces moved to :mod:`advantage.core.spaces` (the collectors and the networks,
below the envs, read them); this name stays so that an env written against
``advantage.envs.spaces.Words`` keeps working. New code imports ``advantage.Words``."""

from advantage.core.spaces import MASK_KEY, ObsLayout, Words, words

__all__ = ["MASK_KEY", "ObsLayout", "Words", "words"]
