"""Fleet events, the fleet summary and the live stream through the API (issue 5, items 4-5),
on SQLite and PostgreSQL.

The channel mission gets a second branch: a west lane ``W`` in the south, the centre of path
choice ``west`` and a shore region of ``only`` (so entering it is the wrong branch for a drifter
on ``only``). Only ``only`` is solved. Drifters then post synthetic tracks (positions in metres
across and along the channel, as in tests/core/test_track.py, whose regions at y = 700 m are
L |x| <= 12.8 m, D |x| >= 19.6 m, T_shore |x| >= 54 m) and the deriver runs synchronously.
"""

import dataclasses
import json
import queue
import threading
from datetime import timedelta

import pytest

from app.core.track import fix_key
from app.jobs.deriver import EventDeriver
from app.services import derivation, tracks
from app.services import fleet_summary as summary_service
from app.services.fleet_summary import fleet_summary
from app.services.policyfiles import LRU
from app.services.tracks import fixes_from, tails_from
from tests.support.telemetry import (
    API,
    as_json,
    derive,
    device,
    events,
    fix_at,
    lonlat,
    post_json,
    register,
    seconds_ago,
    served_sha,
    solve,
    statuses,
    track,
)
from tests.support.webtools import channel_spec, create_channel_mission, window_body


def box(x0: float, y0: float, x1: float, y1: float) -> dict:
    """A lon/lat polygon of a channel-local box (m)."""
    ring = [lonlat(x, y) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))]
    return {"type": "Polygon", "coordinates": [[list(p) for p in ring]]}


def forked_mission(service) -> dict:
    """The channel with a west lane W (x -50..-15 m, y 20..150 m): centre of 'west', shore of
    'only'; 'only' solved."""
    client = service.as_("planner")
    mission = create_channel_mission(client, name="fork")
    base = f"{API}/missions/{mission['id']}"
    regions = channel_spec()["mission"]["regions"]
    lane = {"type": "Feature", "properties": {"label": "W"}, "geometry": box(-50, 20, -15, 150)}
    regions = {**regions, "features": [*regions["features"], lane]}
    assert client.put(f"{base}/regions", json=regions).status_code == 200
    west = {"name": "west", "shore": ["R1"], "center": ["W"]}
    assert client.post(f"{base}/path-choices", json=west).status_code == 201
    only = {"name": "only", "shore": ["R1", "W"], "center": ["C"]}
    assert client.put(f"{base}/path-choices/only", json=only).status_code == 200
    solve(service, mission["id"], path_choices=["only"])
    return mission


def kinds(events_json) -> list[str]:
    return sorted(e["kind"] for e in events_json)


def post_all(service, drifter, fixes) -> None:
    reply = post_json(service, drifter["token"], [as_json(f) for f in fixes]).json()
    assert reply["accepted"] == len(fixes), reply


def test_events_summary_and_acknowledgement(service_factory):
    # The background deriver waits an hour between runs, so nothing but derive() below can
    # derive these fixes: the first check then shows a request does not derive by itself.
    service = service_factory(derive_interval_s=3600)
    mission = forked_mission(service)
    mid = mission["id"]
    names = ("rescue", "beached", "stale", "foreign", "astray")
    drifters = {name: register(service, mid, name) for name in names}
    served = served_sha(service, drifters["rescue"])
    recent = seconds_ago(200)
    # Drifts into danger at x = 36 m, actuates back to the centre line (target).
    rescue = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], "dddaaaaddd", recent,
                   policy_sha=served[:8], battery_v=12.4)  # fmt: skip
    # Into the east bank and out and in again: beached twice.
    beaching = track([0, 0, 30, 44, 50, 56, 58, 50, 56], "dddaaaaaa", recent, y0=600)
    # Drifting in the centre an hour ago, nothing since.
    old = track([0] * 5, "ddddd", seconds_ago(3600), y0=800)
    # In the centre, reporting a policy the manifest does not serve.
    foreign = track([0] * 5, "ddddd", recent, y0=800, policy_sha="deadbeef")
    # Down the west lane: the branch not assigned.
    astray = track([-30] * 4, "dddd", recent, y0=140)
    post_all(service, drifters["rescue"], rescue[5:])  # the later half first
    post_all(service, drifters["rescue"], rescue[:5])
    for name, fixes in (("beached", beaching), ("stale", old), ("foreign", foreign),
                        ("astray", astray)):  # fmt: skip
        post_all(service, drifters[name], fixes)
    assert events(service) == []  # derived in the background, not by the request
    derive(service)

    by_drifter = {name: events(service, drifter_id=d["id"]) for name, d in drifters.items()}
    assert kinds(by_drifter["rescue"]) == ["danger", "target"]
    assert kinds(by_drifter["beached"]) == ["beached", "beached", "danger"]
    assert kinds(by_drifter["stale"]) == ["stale"]
    assert kinds(by_drifter["foreign"]) == ["policy_mismatch"]
    assert "wrong_branch" in kinds(by_drifter["astray"])
    danger, = (e for e in by_drifter["rescue"] if e["kind"] == "danger")  # fmt: skip
    assert danger["t"] == rescue[3].t.isoformat()
    assert danger["detail"]["window"] == "all-day" and danger["detail"]["outside_grid"] is False
    assert (danger["detail"]["lon"], danger["detail"]["lat"]) == (rescue[3].lon, rescue[3].lat)
    (mismatch,) = by_drifter["foreign"]
    assert mismatch["detail"]["reported"] == "deadbeef" and mismatch["detail"]["served"] == served
    (stale,) = by_drifter["stale"]
    assert stale["t"] == old[-1].t.isoformat() and stale["detail"]["age_s"] > 3000
    assert all(e["acknowledged_at"] is None for e in events(service))

    # Newest first; kind and drifter filters.
    everything = events(service)
    assert [e["t"] for e in everything] == sorted((e["t"] for e in everything), reverse=True)
    assert {e["kind"] for e in events(service, kind="danger")} == {"danger"}
    assert len(events(service, kind="danger")) == sum(e["kind"] == "danger" for e in everything)
    assert events(service, kind="nonsense") == []
    assert events(service, limit=2) == everything[:2]

    # Acknowledging: planners, once, and the open filter leaves it out.
    viewer = service.as_("viewer")
    assert viewer.post(f"{API}/events/{danger['id']}/acknowledge").status_code == 403
    planner = service.as_("planner")
    assert planner.post(f"{API}/events/424242/acknowledge").status_code == 404
    r = planner.post(f"{API}/events/{danger['id']}/acknowledge")
    assert r.status_code == 200
    acked = r.json()
    assert acked["acknowledged_by"] == "planner" and acked["acknowledged_at"]
    assert {k: v for k, v in acked.items() if not k.startswith("acknowledged")} == {
        k: v for k, v in danger.items() if not k.startswith("acknowledged")
    }
    admin = service.client.post(
        f"{API}/events/{danger['id']}/acknowledge", headers=service.auth("admin")
    )
    assert admin.json() == acked  # the first acknowledgement stands
    still_open = events(service, open="true")
    assert danger["id"] not in {e["id"] for e in still_open}
    assert len(still_open) == len(everything) - 1

    # Fleet summary.
    summary = {s["name"]: s for s in service.as_("viewer").get(f"{API}/fleet").json()}
    assert list(summary) == list(names)
    rs = summary["rescue"]
    assert (rs["drifter_id"], rs["mission_id"], rs["path_choice"]) == (
        drifters["rescue"]["id"],
        mid,
        "only",
    )
    assert rs["fixes"] == 10 and rs["last_fix"]["t"] == rescue[-1].t.isoformat()  # by fix time
    assert (rs["mode"], rs["battery_v"], rs["last_fix"]["seq"]) == ("drift", 12.4, 9)
    assert rs["branch_reached"] == "only"
    assert rs["actuated_fraction"] == 4 / 9  # 4 of 9 intervals start actuating
    assert rs["alerts"] == {"target": 1}  # the danger is acknowledged
    assert summary["beached"]["alerts"] == {"beached": 2, "danger": 1}
    assert summary["beached"]["mode"] == "actuate" and summary["beached"]["battery_v"] is None
    assert summary["stale"]["alerts"] == {"stale": 1}
    assert summary["astray"]["branch_reached"] == "west"
    assert summary["astray"]["alerts"]["wrong_branch"] == 1

    # A later recompute keeps the acknowledgement; a stale drifter that reports is not stale.
    post_all(
        service,
        drifters["rescue"],
        track([0, 0], "dd", rescue[-1].t + timedelta(seconds=2), y0=680),
    )
    post_all(service, drifters["stale"], [fix_at(0, 700, seconds_ago(5))])
    derive(service)
    after = {e["id"]: e for e in events(service)}
    assert after[danger["id"]] == acked
    assert kinds(events(service, drifter_id=drifters["stale"]["id"])) == []
    summary = {s["name"]: s for s in service.as_("viewer").get(f"{API}/fleet").json()}
    assert summary["rescue"]["fixes"] == 12 and summary["stale"]["alerts"] == {}


def test_fleet_summary_filters_by_mission(service):
    mission = forked_mission(service)
    other = create_channel_mission(service.as_("planner"), name="other")
    a = register(service, mission["id"], "a")
    register(service, other["id"], "b")
    post_all(service, a, [fix_at(-30, 100, seconds_ago(60), battery_v=11.9)])
    viewer = service.as_("viewer")
    (only,) = viewer.get(f"{API}/fleet", params={"mission_id": mission["id"]}).json()
    assert only["name"] == "a" and only["branch_reached"] == "west" and only["battery_v"] == 11.9
    (b,) = viewer.get(f"{API}/fleet", params={"mission_id": other["id"]}).json()
    assert (b["fixes"], b["last_fix"], b["mode"], b["branch_reached"]) == (0, None, None, None)
    assert b["actuated_fraction"] == 0.0 and b["alerts"] == {}
    assert len(viewer.get(f"{API}/fleet").json()) == 2
    r = viewer.get(f"{API}/fleet", params={"mission_id": 424242})
    assert r.status_code == 404 and "424242" in r.json()["detail"]


def test_fleet_summary_follows_late_fixes_and_region_changes(service):
    """The summary is cached per drifter between polls; what it was computed from changing
    (a late fix, the mission's regions) shows at the next poll."""
    mission = forked_mission(service)
    a = register(service, mission["id"], "a")
    now = seconds_ago(60)
    post_all(service, a, [fix_at(-30, 100, now)])
    viewer = service.as_("viewer")
    (first,) = viewer.get(f"{API}/fleet").json()
    assert (first["fixes"], first["branch_reached"], first["actuated_fraction"]) == (1, "west", 0)
    # A fix from before the last one: counted, and its interval is actuated; last fix unchanged.
    post_all(service, a, [fix_at(-30, 90, now - timedelta(seconds=60), mode="actuate")])
    (late,) = viewer.get(f"{API}/fleet").json()
    assert (late["fixes"], late["actuated_fraction"]) == (2, 1.0)
    assert late["last_fix"] == first["last_fix"]
    # The west lane moves downstream: the fixes are no longer on any branch.
    base = f"{API}/missions/{mission['id']}/regions"
    regions = viewer.get(base).json()
    for feature in regions["features"]:
        if feature["properties"]["label"] == "W":
            feature["geometry"] = box(-50, 300, -15, 400)
    assert service.as_("planner").put(base, json=regions).status_code == 200
    (moved,) = viewer.get(f"{API}/fleet").json()
    assert moved["branch_reached"] is None and moved["fixes"] == 2


class Subscriber:
    """An SSE client on ``/stream``: a thread reads lines into a queue, so every wait has a
    timeout instead of blocking the test."""

    def __init__(self, service) -> None:
        self._stream = service.client.stream("GET", f"{API}/stream", headers=service.auth("viewer"))
        self.response = self._stream.__enter__()
        self.lines: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for line in self.response.iter_lines():
                self.lines.put(line)
        except Exception as error:  # closed under the reader: the test is over
            self.lines.put(error)

    def next_message(self, timeout: float = 20.0) -> tuple[str, dict | str]:
        """The next message: ``(event type, data)``, or ``("comment", text)``."""
        fields: dict[str, str] = {}
        while True:
            line = self.lines.get(timeout=timeout)
            assert not isinstance(line, Exception), line
            if line == "":
                if fields:
                    kind = fields.get("event", "message")
                    return kind, json.loads(fields["data"])
                continue
            if line.startswith(":"):
                return "comment", line[1:].strip()
            name, _, value = line.partition(":")
            fields[name] = value.removeprefix(" ")

    def close(self) -> None:
        self._stream.__exit__(None, None, None)
        self._thread.join(timeout=10)


def test_the_live_stream_carries_fixes_and_events(service):
    mission = create_channel_mission(service.as_("planner"))
    solve(service, mission["id"])
    drifter = register(service, mission["id"], "live")
    subscriber = Subscriber(service)
    try:
        assert subscriber.response.status_code == 200
        assert subscriber.response.headers["content-type"].startswith("text/event-stream")
        assert subscriber.next_message() == ("comment", "connected")
        fixes = track([0, 0, 16, 36], "ddda", seconds_ago(120), battery_v=12.0)
        r = post_json(
            service, drifter["token"], [as_json(f) for f in reversed(fixes)] + [as_json(fixes[0])]
        )
        assert statuses(r.json()) == ["accepted"] * 4 + ["duplicate"]
        received = [subscriber.next_message() for _ in fixes]
        assert [k for k, _ in received] == ["fix"] * 4
        assert [d["t"] for _, d in received] == [f.t.isoformat() for f in fixes]  # fix-time order
        first = received[0][1]
        assert (first["drifter_id"], first["drifter"], first["seq"]) == (drifter["id"], "live", 0)
        assert (first["lat"], first["lon"], first["mode"], first["battery_v"]) == (
            fixes[0].lat, fixes[0].lon, "drift", 12.0,
        )  # fmt: skip
        # A resend is not news.
        assert statuses(post_json(service, drifter["token"], [as_json(fixes[1])]).json()) == [
            "duplicate"
        ]
        derive(service)
        kind, data = subscriber.next_message()
        assert kind == "event", (kind, data)
        assert (data["drifter_id"], data["drifter"], data["kind"]) == (
            drifter["id"],
            "live",
            "danger",
        )
        assert data["t"] == fixes[3].t.isoformat()
        (stored,) = events(service)
        assert (stored["kind"], stored["t"]) == (data["kind"], data["t"])
        # Derived again with nothing new: no second message.
        derive(service)
        latest = fix_at(0, 500, fixes[-1].t + timedelta(seconds=2))
        post_json(service, drifter["token"], [as_json(latest)])
        assert subscriber.next_message() == (
            "fix",
            {**received[0][1], **as_json(latest), "seq": None, "battery_v": None},
        )
    finally:
        subscriber.close()
    assert service.client.app.state.runtime.broker.subscribers == 0
    # Device secrets cannot subscribe.
    r = service.client.get(f"{API}/stream", headers=device(drifter["token"]))
    assert r.status_code == 401


def test_derivation_is_once_per_event_and_a_failing_drifter_holds_up_no_other(service):
    # The service's own deriver would derive (and publish to its broker) some of these events
    # first: only the two derivers below may run.
    service.client.app.state.runtime.deriver.stop()
    # A mission with a time-of-day window and a tidal-phase one: the event replay (which
    # selects policies from one clock) refuses its drifters.
    client = service.as_("planner")
    tidal = create_channel_mission(client, name="tidal")
    window = window_body(channel_spec()["windows"][0])
    window["name"], window["validity"] = "tide", {"kind": "tidal_phase", "start": 0.0, "end": 0.0}
    r = client.post(f"{API}/missions/{tidal['id']}/windows", json=window)
    assert r.status_code == 201, r.text
    solve(service, tidal["id"])
    first = register(service, tidal["id"], "tidal")  # derived first: the lowest id
    channel = create_channel_mission(service.as_("planner"), name="channel")
    solve(service, channel["id"])
    fleet = [register(service, channel["id"], f"d{k:02d}") for k in range(12)]
    rescue = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], "dddaaaaddd", seconds_ago(300))
    for drifter in (first, *fleet):
        post_all(service, drifter, rescue)

    # Two derivers at once, as two server processes would run them (each with its own lock).
    app = service.client.app.state.runtime
    published: list[dict] = []
    derivers = [
        EventDeriver(app.sessions, app.store, interval_s=3600.0, stale_after_s=600.0,
                     publish=lambda kind, data: published.append(data))
        for _ in range(2)
    ]  # fmt: skip
    start = threading.Barrier(2)
    failures: list[BaseException] = []

    def run(deriver):
        start.wait()
        try:
            deriver.run_once(sweep=True)
        except BaseException as error:
            failures.append(error)

    threads = [threading.Thread(target=run, args=(d,)) for d in derivers]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert failures == []
    stored = events(service)
    assert len(stored) == 2 * len(fleet)
    assert sorted((e["drifter_id"], e["kind"]) for e in stored) == sorted(
        (d["id"], kind) for d in fleet for kind in ("danger", "target")
    )
    # Each event published once, by whichever deriver inserted it.
    assert sorted((p["drifter_id"], p["kind"]) for p in published) == sorted(
        (e["drifter_id"], e["kind"]) for e in stored
    )
    # with the stored event's id, so a dashboard can acknowledge what it was sent
    assert sorted(p["id"] for p in published) == sorted(e["id"] for e in stored)
    assert events(service, drifter_id=first["id"]) == []


def test_fixes_from_reads_the_tail_only_while_no_fix_arrived_before_it(service):
    mission = create_channel_mission(service.as_("planner"), name="tail")
    a = register(service, mission["id"], "a")
    fixes = track([0.0] * 10, "d" * 10, seconds_ago(300))
    post_all(service, a, fixes[:6])
    sessions = service.client.app.state.runtime.sessions

    def tail(key_fix, count):
        with sessions() as s:
            found = fixes_from(s, a["id"], fix_key(key_fix), count)
        return None if found is None else [f.seq for f in found]

    assert tail(fixes[4], 4) == [4, 5]
    assert tail(fixes[4], 3) is None  # a count that is not the drifter's: read it whole
    post_all(service, a, fixes[6:])
    assert tail(fixes[4], 4) == [4, 5, 6, 7, 8, 9]
    # A fix at the key's time with a greater seq is in the tail; one with a smaller seq, or
    # any earlier fix, arrived before the key.
    post_all(service, a, [dataclasses.replace(fixes[4], seq=40)])
    assert tail(fixes[4], 4) == [4, 40, 5, 6, 7, 8, 9]
    post_all(service, a, [dataclasses.replace(fixes[4], seq=3, t=fixes[4].t)])
    assert tail(fixes[4], 4) is None and tail(fixes[4], 5) == [4, 40, 5, 6, 7, 8, 9]
    post_all(service, a, [dataclasses.replace(fixes[0], seq=50, t=fixes[0].t - timedelta(1))])
    assert tail(fixes[4], 5) is None
    assert tail(fixes[0], 0) is None and tail(fixes[0], 1) is not None


@pytest.mark.parametrize("per_statement", [1, 100])
def test_tails_of_many_drifters_are_read_together_each_judged_alone(
    service, monkeypatch, per_statement
):
    monkeypatch.setattr(tracks, "TAILS_PER_STATEMENT", per_statement)
    mission = create_channel_mission(service.as_("planner"), name="tails")
    a, b = register(service, mission["id"], "a"), register(service, mission["id"], "b")
    fixes = track([0.0] * 6, "d" * 6, seconds_ago(300))
    for drifter in (a, b):
        post_all(service, drifter, fixes)
    post_all(service, b, [dataclasses.replace(fixes[1], seq=7, t=fixes[1].t)])  # late for b
    cursors = {
        a["id"]: (fix_key(fixes[3]), 3),
        b["id"]: (fix_key(fixes[3]), 3),
        424242: (fix_key(fixes[0]), 0),
    }
    with service.client.app.state.runtime.sessions() as s:
        tails = tails_from(s, cursors)
    assert {k: v and [f.seq for f in v] for k, v in tails.items()} == {
        a["id"]: [3, 4, 5],
        b["id"]: None,
        424242: None,
    }


def test_resumed_derivations_and_extended_summaries_equal_ones_from_scratch(service, monkeypatch):
    """The deriver resumes each drifter's replay from its checkpoint and the fleet summary
    extends its cached summaries: after timely batches, fixes at a time already stored and a
    late fix, both equal what a deriver and a summary with nothing kept compute."""
    state = service.client.app.state.runtime
    state.deriver.stop()  # derived below, when each batch is stored
    mission = forked_mission(service)
    a, b = register(service, mission["id"], "a"), register(service, mission["id"], "b")
    rescue = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], "dddaaaaddd", seconds_ago(500))
    beaching = track([0, 0, 30, 44, 50, 56, 58, 50, 56], "dddaaaaaa", seconds_ago(400))
    beaching = [dataclasses.replace(f, seq=100 + k) for k, f in enumerate(beaching)]
    west = track([-30.0] * 4, "dddd", seconds_ago(300), y0=110.0)  # the branch not taken
    west = [dataclasses.replace(f, seq=200 + k) for k, f in enumerate(west)]
    twin = dataclasses.replace(beaching[3], seq=150)  # at a stored time, after its fix
    early_twin = dataclasses.replace(west[3], seq=199)  # at a stored time, before its fix
    late = dataclasses.replace(rescue[5], t=rescue[5].t + timedelta(seconds=1), seq=55)
    batches = [rescue[:3], rescue[3:7], rescue[7:], beaching[:4], [twin], beaching[4:8],
               [beaching[8], *west[:2]], west[2:], [early_twin], [late]]  # fmt: skip
    whole_reads: list[int] = []  # drifters whose whole track was read
    read_whole = tracks.drifter_fixes
    for reader in (derivation, summary_service):  # the deriver's and the summary's whole reads
        monkeypatch.setattr(
            reader, "drifter_fixes",
            lambda session, drifter_id: whole_reads.append(drifter_id) or read_whole(session, drifter_id),
        )  # fmt: skip
    reads = []
    for batch in batches:
        for drifter in (a, b):
            post_all(service, drifter, batch)
        whole_reads.clear()
        state.deriver.run_once(sweep=False)
        with state.sessions() as s:
            extended = fleet_summary(s, mission["id"], state.fleet_tracks)
        reads.append(whole_reads.count(a["id"]))
        # b again from scratch: a new deriver has no checkpoint, an empty cache no summary.
        scratch = EventDeriver(state.sessions, state.store, interval_s=3600.0,
                               stale_after_s=600.0, publish=lambda kind, data: None)  # fmt: skip
        scratch.mark(b["id"])
        scratch.run_once(sweep=False)
        with state.sessions() as s:
            from_scratch = fleet_summary(s, mission["id"], LRU(4))
        assert [_track_of(d) for d in extended] == [_track_of(from_scratch[1])] * 2
        assert _events_of(service, a) == _events_of(service, b)
    # Read whole by both at the first batch and after each fix that arrived before the
    # checkpoints (the early twin, the late fix); otherwise only the fixes since.
    assert reads == [2] + [0] * 7 + [2, 2]
    assert extended[0]["fixes"] == len(rescue) + len(beaching) + len(west) + 3
    kinds = {kind for kind, _, _ in _events_of(service, a)}
    assert {"danger", "target", "beached", "wrong_branch"} <= kinds


def _track_of(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("drifter_id", "name")}


def _events_of(service, drifter: dict) -> list[tuple]:
    return [(e["kind"], e["t"], e["detail"]) for e in events(service, drifter_id=drifter["id"])]
