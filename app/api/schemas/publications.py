"""Publications: the frozen policy sets drifter manifests serve, and the check before one."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    Field,
    StringConstraints,
)

from app.api.schemas.base import (
    NO_CONTROL,
    _In,
)
from app.api.schemas.missions import Validity


class PublicationEntryOut(BaseModel):
    window: str
    path_choice: str
    policy_id: int
    sha256: str
    current: bool = Field(description="Built from the mission's inputs when it was published.")


ProblemKind = Literal["missing", "outdated", "uncertified", "failing", "uncovered"]


class PublishProblemOut(BaseModel):
    """One reason a publication is refused: a (window, path choice) without a policy
    (``missing``: no override publishes it), whose policy is ``outdated``, ``uncertified`` or
    ``failing``, or a part of the validity cycle no window covers (``uncovered``)."""

    kind: ProblemKind
    message: str = Field(description="What is wrong, in words.")
    window: str | None = None
    path_choice: str | None = None
    policy_id: int | None = None


class OverrideOut(BaseModel):
    reason: str
    by: str = Field(description="Name of the token that published despite the problems.")
    at: datetime
    problems: list[PublishProblemOut] = Field(description="What was refused and overridden.")


class PublicationOut(BaseModel):
    """A frozen policy set: what drifter manifests serve from its creation until the next."""

    id: int
    mission_id: int
    created_at: datetime
    created_by: str = Field(description="Name of the token that published it.")
    entries: list[PublicationEntryOut]
    override: OverrideOut | None = Field(
        description="Published despite refused problems, and why; null: nothing was refused."
    )


Reason = Annotated[
    str,
    StringConstraints(strip_whitespace=True, min_length=1, max_length=500, pattern=NO_CONTROL),
]


class OverrideIn(_In):
    reason: Reason = Field(description="Why the set goes out despite the problems (recorded).")


class PublishIn(_In):
    override: OverrideIn | None = Field(
        None,
        description="Publish even with outdated, uncertified or failing policies or uncovered "
        "parts of the cycle; recorded on the publication. Without it such a set is refused.",
    )


class CheckedEntryOut(BaseModel):
    window: str
    path_choice: str
    current_inputs: list[str] = Field(
        description="The inputs hash a solve of this pair would have now, one per method: a "
        "job or policy of the pair with another hash is outdated."
    )
    policy_id: int | None = Field(description="The policy a publication would freeze now.")
    sha256: str | None
    current: bool | None = Field(description="That policy is built from the current inputs.")
    certified: bool | None = Field(
        description="Its feasibility report has a certificate that passed."
    )
    feasible: bool | None = Field(description="Its feasibility report passed.")


class PublicationCheckOut(BaseModel):
    """What ``POST …/publish`` would freeze now, and every reason it would refuse to."""

    mission_id: int
    ready: bool = Field(description="Nothing is refused: publishing needs no override.")
    blocked: bool = Field(
        description="No window or path choice, or a pair without a policy: no override helps."
    )
    refusal: str | None = Field(description="The 409 a publish without an override answers.")
    entries: list[CheckedEntryOut]
    uncovered: list[Validity] = Field(description="Parts of the cycle no window covers.")
    problems: list[PublishProblemOut]
