"""Which policy a drifter uses in each tidal window: the manifest's one rule, and publishing.

Before a mission is published, a drifter gets, per window, the newest policy built from the
mission's current inputs (:func:`newest_policies`). Once a planner has published
(:func:`publish`), it gets what the mission's latest publication froze, whatever has been
solved since, so a re-solve while drifters are out does not silently change what they
download; a window or path choice added after that publication waits for the next one.
Everything that asks which policy a drifter runs (its manifest, the event deriver's policy
check, the planner's simulations) goes through :func:`manifest_policies`.

A publication is refused (:func:`check_publication` says why) while a policy it would freeze
is outdated (not built from the mission's current inputs), uncertified (its feasibility
report carries no ``certificate`` with ``"ok": true``) or failing (``"ok": false``), or while
part of the validity cycle has no window; a planner's override with a reason publishes it
anyway, and the publication keeps the reason and the problems it overrode.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.onboard.format import VALIDITY_PERIODS
from app.core.reach import METHODS
from app.db.models import (
    Mission,
    PathChoice,
    Policy,
    Publication,
    PublicationEntry,
    TidalWindow,
    utcnow,
)
from app.services.errors import Conflict
from app.services.solves import built_from_current_inputs, current_inputs_hash

__all__ = [
    "CheckedEntry",
    "PolicyState",
    "PublicationCheck",
    "PublishProblem",
    "check_publication",
    "latest_publication",
    "manifest_policies",
    "newest_policies",
    "policy_state",
    "publish",
    "uncovered",
]


def newest_policies(
    session: Session, mission: Mission, choice: PathChoice
) -> dict[str, tuple[TidalWindow, Policy]]:
    """Window name → (window, policy) for every window that has a policy for ``choice``.

    The policy is the newest built from the current inputs, so a solve of older inputs that
    finished later does not displace it; until a window is re-solved after an edit, its
    newest older policy stands in.
    """
    out = {}
    for window in mission.windows:
        current = [current_inputs_hash(session, window, choice, m) for m in METHODS]
        newest = (
            select(Policy)
            .where(Policy.window_id == window.id, Policy.path_choice_id == choice.id)
            .order_by(Policy.id.desc())
            .limit(1)
        )
        policy = session.scalar(newest.where(Policy.inputs_hash.in_(current)))
        policy = policy or session.scalar(newest)
        if policy is not None:
            out[window.name] = (window, policy)
    return out


def latest_publication(session: Session, mission: Mission) -> Publication | None:
    return session.scalar(
        select(Publication)
        .where(Publication.mission_id == mission.id)
        .order_by(Publication.id.desc())
        .limit(1)
    )


def manifest_policies(
    session: Session, mission: Mission, choice: PathChoice
) -> dict[str, tuple[TidalWindow, Policy]]:
    """Window name → (window, policy) a drifter on ``choice`` is served: the latest
    publication's entries once the mission has one, else :func:`newest_policies`. Windows are
    in the mission's order; a window without a policy is absent."""
    publication = latest_publication(session, mission)
    if publication is None:
        return newest_policies(session, mission, choice)
    frozen = {
        e.window_id: e.policy_id for e in publication.entries if e.path_choice_id == choice.id
    }
    return {
        w.name: (w, session.get(Policy, frozen[w.id])) for w in mission.windows if w.id in frozen
    }


# -- what may be published ------------------------------------------------------------------


@dataclass(frozen=True)
class PolicyState:
    """What a policy is now: ``current`` built from its mission's current inputs,
    ``certified`` its feasibility report carries a certificate that passed, ``feasible`` the
    report itself passed."""

    current: bool
    certified: bool
    feasible: bool


def _state(policy: Policy, current: bool) -> PolicyState:
    certificate = policy.feasibility.get("certificate")
    return PolicyState(
        current=current,
        certified=isinstance(certificate, dict) and certificate.get("ok") is True,
        feasible=policy.feasibility.get("ok") is True,
    )


def policy_state(
    session: Session, policy: Policy, window: TidalWindow, choice: PathChoice
) -> PolicyState:
    """The state of ``policy`` as the policy of (``window``, ``choice``)."""
    return _state(policy, built_from_current_inputs(session, policy, window, choice))


@dataclass(frozen=True)
class PublishProblem:
    """One reason to refuse a publication. ``kind``: ``missing`` (no policy: nothing an
    override can publish), ``outdated``, ``uncertified``, ``failing`` (naming the window,
    path choice and policy) or ``uncovered`` (a part of the cycle no window covers)."""

    kind: str
    message: str
    window: str | None = None
    path_choice: str | None = None
    policy_id: int | None = None


@dataclass(frozen=True)
class CheckedEntry:
    """One (window, path choice): the policy a publication would freeze now (None: none
    yet), its state, and the inputs hashes a solve of the pair would have now (one per
    method), so a client can tell which of its jobs and policies are outdated."""

    window: str
    path_choice: str
    current_inputs: list[str]
    policy: Policy | None
    state: PolicyState | None


@dataclass(frozen=True)
class PublicationCheck:
    entries: list[CheckedEntry]
    uncovered: list[tuple[str, float, float]]
    """(validity kind, start, end) of each part of a cycle no window covers."""
    problems: list[PublishProblem]
    refusal: str | None
    """What a publish without an override answers (409); None: nothing to refuse."""

    @property
    def blocked(self) -> bool:
        """No window or path choice, or a pair without a policy: no override publishes."""
        return not self.entries or any(p.kind == "missing" for p in self.problems)


def uncovered(ranges: Iterable[tuple[float, float]], period: float) -> list[tuple[float, float]]:
    """The parts of a cycle ``[0, period)`` that no range ``start ≤ v < end`` covers (a range
    with ``end < start`` wraps past the end of the cycle, ``start == end`` is all of it), as
    ``(start, end)`` in the same convention, in cycle order: a part that runs on past the end
    of the cycle is one wrapping range."""
    spans = []
    for start, end in ranges:
        if start == end:
            return []
        spans += [(start, end)] if start < end else [(start, period), (0.0, end)]
    gaps, reached = [], 0.0
    for start, end in sorted(spans):
        if start > reached:
            gaps.append((reached, start))
        reached = max(reached, end)
    if reached < period:
        gaps.append((reached, period))
    if len(gaps) > 1 and gaps[0][0] == 0.0 and gaps[-1][1] == period:
        gaps = [*gaps[1:-1], (gaps[-1][0], gaps[0][1])]
    return [(start, 0.0 if end == period else end) for start, end in gaps]


def _clock(seconds: float) -> str:
    hours, rest = divmod(round(seconds), 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours:02d}:{minutes:02d}" + (f":{secs:02d}" if secs else "")


def _gap(kind: str, start: float, end: float) -> str:
    if kind == "time_of_day":
        return f"from {_clock(start)} to {_clock(end)} UTC"
    return f"from {start:g}° to {end:g}° of tidal phase"


def _pairs(problems: Sequence[PublishProblem]) -> str:
    names = [f"({p.window}, {p.path_choice})" for p in problems]
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


_KINDS = {
    "outdated": ("outdated (solved from inputs the mission no longer has)",
                 "solve the outdated pairs again"),
    "uncertified": ("uncertified (no safety certificate that passed)",
                    "re-solve or fix the uncertified ones"),
    "failing": ("failing (entry cells cannot reach the centre in time)",
                "fix what makes the failing ones fail"),
}  # fmt: skip


def _refusal(mission: Mission, problems: Sequence[PublishProblem], gaps: Sequence) -> str:
    parts, advice = [], []
    for kind, (what, todo) in _KINDS.items():
        named = [p for p in problems if p.kind == kind]
        if named:
            one = len(named) == 1
            parts.append(
                f"the polic{'y' if one else 'ies'} of {_pairs(named)} {'is' if one else 'are'} {what}"
            )
            advice.append(todo)
    if gaps:
        parts.append(f"the cycle is not covered {' or '.join(_gap(*g) for g in gaps)}")
        advice.append("add windows for the uncovered parts")
    return (
        f"mission {mission.name!r} was not published: {'; '.join(parts)}; "
        f"{', '.join(advice)}, or publish with an override that gives a reason "
        '({"override": {"reason": "..."}})'
    )


def _entry_problems(
    window: TidalWindow, choice: PathChoice, policy: Policy, state: PolicyState
) -> list[PublishProblem]:
    feasibility = policy.feasibility
    found = []
    if not state.current:
        found.append(("outdated", "is outdated: the mission's inputs changed since it was solved"))
    if not state.certified:
        passed = isinstance(feasibility.get("certificate"), dict)
        why = "its safety certificate did not pass" if passed else "it has no safety certificate"
        found.append(("uncertified", f"is uncertified: {why}"))
    if not state.feasible:
        cells = ""
        if "failing_cells" in feasibility and "entry_cells" in feasibility:
            cells = f" ({feasibility['failing_cells']} of {feasibility['entry_cells']} entry cells)"
        found.append(("failing", f"is failing: its feasibility check did not pass{cells}"))
    pair = f"({window.name}, {choice.name})"
    return [
        PublishProblem(kind, f"{pair}: policy #{policy.id} {text}", window.name, choice.name,
                       policy.id)
        for kind, text in found
    ]  # fmt: skip


def check_publication(session: Session, mission: Mission) -> PublicationCheck:
    """What :func:`publish` would freeze now and every reason it would refuse to."""
    if not mission.windows or not mission.path_choices:
        nothing = (
            f"mission {mission.name!r} has no tidal window or no path choice: nothing to publish"
        )
        return PublicationCheck([], [], [], nothing)
    entries, missing, problems = [], [], []
    for choice in mission.path_choices:
        served = newest_policies(session, mission, choice)
        for window in mission.windows:
            hashes = [current_inputs_hash(session, window, choice, m) for m in METHODS]
            if window.name not in served:
                message = f"({window.name}, {choice.name}) has no policy yet"
                missing.append(PublishProblem("missing", message, window.name, choice.name))
                entries.append(CheckedEntry(window.name, choice.name, hashes, None, None))
                continue
            policy = served[window.name][1]
            state = _state(policy, policy.inputs_hash in hashes)
            entries.append(CheckedEntry(window.name, choice.name, hashes, policy, state))
            problems += _entry_problems(window, choice, policy, state)
    gaps = []
    for kind in dict.fromkeys(w.validity_kind for w in mission.windows):
        ranges = [(w.start, w.end) for w in mission.windows if w.validity_kind == kind]
        gaps += [(kind, start, end) for start, end in uncovered(ranges, VALIDITY_PERIODS[kind])]
    problems += [PublishProblem("uncovered", f"the cycle is not covered {_gap(*g)}") for g in gaps]
    if missing:
        refusal = (
            f"no policy yet for (window, path choice) {_pairs(missing)} "
            f"of mission {mission.name!r}: run a solve and publish when it has finished"
        )
    else:
        refusal = _refusal(mission, problems, gaps) if problems else None
    return PublicationCheck(entries, gaps, missing + problems, refusal)


def publish(
    session: Session, mission: Mission, created_by: str, override_reason: str | None = None
) -> Publication:
    """Freeze, per (window, path choice), the policy :func:`newest_policies` gives now.

    Raises Conflict when the mission has no window or path choice, naming every
    (window, path choice) that has no policy yet, or, without ``override_reason``, with
    :func:`check_publication`'s sentence naming every outdated, uncertified or failing policy
    and every uncovered part of the cycle. With a reason such a set is published, and the
    publication records the reason and the problems it overrode; a reason when nothing is
    refused is not recorded. The caller commits.
    """
    check = check_publication(session, mission)
    if check.blocked or (check.refusal is not None and not override_reason):
        raise Conflict(check.refusal)
    windows = {w.name: w for w in mission.windows}
    choices = {c.name: c for c in mission.path_choices}
    entries = [
        PublicationEntry(
            window_id=windows[e.window].id, path_choice_id=choices[e.path_choice].id,
            policy_id=e.policy.id, current=e.state.current,
        )
        for e in check.entries
    ]  # fmt: skip
    overridden = bool(check.problems)
    publication = Publication(
        mission_id=mission.id, created_at=utcnow(), created_by=created_by, entries=entries,
        override_reason=override_reason if overridden else None,
        override_problems=[asdict(p) for p in check.problems] if overridden else None,
    )  # fmt: skip
    session.add(publication)
    session.flush()
    return publication
