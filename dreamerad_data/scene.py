"""The Scene: identity and provenance around the scorer's input arrays (``eval.pdm.inputs.SceneInputs``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from eval.pdm.inputs import InputError, SceneInputs

#: Splits a scene may belong to.
SPLITS: tuple[str, ...] = ("train", "val", "test", "dev")


@dataclass(frozen=True)
class SceneIdentity:
    """Who the scene is. ``timestamp_us`` is the planning frame's time; ``previous_token`` the frame 0.5 s earlier
    (for extended comfort, None when unknown); ``stage`` 1 or 2 and ``parent_token`` for two-stage sets."""

    token: str
    log_name: str
    timestamp_us: int
    split: str
    kind: str
    previous_token: str | None = None
    stage: int | None = None
    parent_token: str | None = None

    def validate(self) -> None:
        """Non-empty token/log/kind, a known split, a consistent two-stage pair."""
        tok = self.token
        if not isinstance(tok, str) or not tok:
            raise InputError("identity.token", "must be a non-empty string")
        if not self.log_name:
            raise InputError("identity.log_name", "must be non-empty", tok)
        if self.split not in SPLITS:
            raise InputError("identity.split", f"unknown split {self.split!r} (expected one of {', '.join(SPLITS)})", tok)
        if not self.kind:
            raise InputError("identity.kind", "must be non-empty", tok)
        if self.stage not in (None, 1, 2):
            raise InputError("identity.stage", f"must be 1, 2 or empty, got {self.stage!r}", tok)
        if self.stage == 2 and not self.parent_token:
            raise InputError("identity.parent_token", "a stage-2 scene needs its parent token", tok)


@dataclass(frozen=True)
class Provenance:
    """Where the scene came from: ``source`` (synthetic, navsim_cache, golden, mcap), the generator or importer with
    its version, the seed that made it (None for imports), situation ``tags`` and a one-line description."""

    source: str
    generator: str
    seed: int | None = None
    tags: tuple[str, ...] = field(default_factory=tuple)
    description: str = ""


@dataclass(frozen=True)
class Scene:
    """One planning frame: identity, the scorer's arrays (``inputs``) and provenance."""

    identity: SceneIdentity
    inputs: SceneInputs
    provenance: Provenance

    @property
    def token(self) -> str:
        """The scene token."""
        return self.identity.token

    def validate(self) -> None:
        """Validate identity and inputs; errors name the token and the field."""
        self.identity.validate()
        if self.inputs.token != self.identity.token:
            raise InputError("inputs.token", f"differs from identity.token ({self.inputs.token!r})", self.identity.token)
        if self.inputs.time_us != self.identity.timestamp_us:
            raise InputError("identity.timestamp_us", "differs from the initial ego state's time", self.identity.token)
        self.inputs.validate()
