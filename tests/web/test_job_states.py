"""Job states live in ``app/jobs/states.py``: no other module of ``app/`` spells one, and each
move refuses the states it does not leave from."""

import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from sqlalchemy import create_engine
from sqlalchemy.orm import Session

from app.db.models import Base, Job
from app.jobs.states import IllegalTransition, JobStatus

APP = Path(__file__).resolve().parents[2] / "app"
STATES = APP / "jobs" / "states.py"
SHARED_WORDS = {APP / "core" / "fixes.py": {"accepted"}}
"""Besides the job states' enum, the one other place a state's name may be spelled:
``FixVerdict``, the telemetry ingest's answer per fix (``accepted | duplicate | rejected``),
which shares one word with it."""
NAMES = "|".join(JobStatus)
LITERAL = re.compile(rf"""["']({NAMES})["']""")
"""A state's name in quotes: a string literal, a key in an f-string, a value in SQL text."""

NOW = datetime(2025, 6, 1, 12, tzinfo=UTC)


def status_literals(text: str) -> list[tuple[int, str]]:
    """(line number, state) of each quoted state name in ``text``."""
    return [
        (number, match.group(1))
        for number, line in enumerate(text.splitlines(), 1)
        for match in LITERAL.finditer(line)
    ]


def test_no_module_but_the_states_module_spells_a_job_state():
    found = []
    for path in sorted(APP.rglob("*.py")):
        if path == STATES:
            continue
        relative = path.relative_to(APP.parent)
        found += [
            f"{relative}:{number}: {word!r}"
            for number, word in status_literals(path.read_text())
            if word not in SHARED_WORDS.get(path, ())
        ]
    assert found == [], "use app.jobs.states.JobStatus"


def test_the_checker_finds_states_in_literals_f_strings_and_sql():
    text = (
        'job.status = "failed"\n'
        "if reply['dismissed']:\n"
        "text(\"UPDATE jobs SET status='running'\")\n"
        "# accepted, in words, is no literal; nor is failed_posts\n"
    )
    assert status_literals(text) == [(1, "failed"), (2, "dismissed"), (3, "running")]


def test_the_states_are_the_ogc_api_processes_names_the_api_answers():
    assert list(JobStatus) == ["accepted", "running", "successful", "failed", "dismissed"]


def job(status: JobStatus, *, attempts: int = 1, max_attempts: int = 3) -> Job:
    return Job(
        id=7, status=status, attempts=attempts, max_attempts=max_attempts, progress=40,
        worker="host:1", lease_expires_at=NOW + timedelta(minutes=1), started_at=NOW,
        error=None, finished_at=None,
    )  # fmt: skip


def test_succeed_stores_the_result_and_ends_the_lease():
    j = job(JobStatus.RUNNING)
    j.succeed(policy_id=3, timings={"solve_s": 1.5}, now=NOW)
    assert (j.status, j.progress, j.policy_id, j.timings) == (
        "successful",
        100,
        3,
        {"solve_s": 1.5},
    )
    assert j.finished_at == NOW and j.lease_expires_at is None and j.error is None


def test_fail_is_final_and_frees_the_worker():
    j = job(JobStatus.RUNNING)
    j.fail("grid too large", NOW)
    assert (j.status, j.error, j.finished_at) == ("failed", "grid too large", NOW)
    assert j.worker is None and j.lease_expires_at is None


def test_requeue_or_fail_requeues_while_attempts_remain():
    j = job(JobStatus.RUNNING, attempts=2, max_attempts=3)
    j.requeue_or_fail("worker lost", NOW)
    assert (j.status, j.error, j.progress) == ("accepted", "worker lost", 0)
    assert j.worker is None and j.lease_expires_at is None and j.finished_at is None


def test_requeue_or_fail_gives_up_after_max_attempts():
    j = job(JobStatus.RUNNING, attempts=3, max_attempts=3)
    j.requeue_or_fail("worker lost", NOW)
    assert (j.status, j.error) == ("failed", "gave up after 3 attempts: worker lost")
    assert j.finished_at == NOW and j.worker is None


@pytest.mark.parametrize("status", [JobStatus.ACCEPTED, JobStatus.RUNNING])
def test_dismiss_cancels_queued_and_running_jobs(status):
    j = job(status)
    j.dismiss(NOW)
    assert (j.status, j.finished_at, j.lease_expires_at) == ("dismissed", NOW, None)


@pytest.mark.parametrize("status", [JobStatus.FAILED, JobStatus.DISMISSED])
def test_retry_requeues_with_a_fresh_attempt_budget(status):
    j = job(status, attempts=3)
    j.error, j.finished_at = "gave up", NOW
    j.retry()
    assert (j.status, j.attempts, j.progress) == ("accepted", 0, 0)
    assert j.error is j.finished_at is j.started_at is j.worker is None


@pytest.mark.parametrize(
    ("status", "move", "refusal"),
    [
        (JobStatus.RUNNING, lambda j: j.retry(), "job 7 is running; only failed or dismissed jobs retry"),
        (JobStatus.ACCEPTED, lambda j: j.retry(), "only failed or dismissed jobs retry"),
        (JobStatus.SUCCESSFUL, lambda j: j.check_retry(), "only failed or dismissed jobs retry"),
        (JobStatus.SUCCESSFUL, lambda j: j.dismiss(NOW), "job 7 is successful; only accepted or running jobs cancel"),
        (JobStatus.FAILED, lambda j: j.dismiss(NOW), "only accepted or running jobs cancel"),
        (JobStatus.DISMISSED, lambda j: j.dismiss(NOW), "only accepted or running jobs cancel"),
        (JobStatus.DISMISSED, lambda j: j.succeed(1, {}, NOW), "only running jobs succeed"),
        (JobStatus.ACCEPTED, lambda j: j.fail("x", NOW), "only running jobs fail"),
        (JobStatus.DISMISSED, lambda j: j.requeue_or_fail("x", NOW), "only running jobs re-queue"),
    ],
)  # fmt: skip
def test_illegal_moves_are_refused_and_change_nothing(status, move, refusal):
    j = job(status)
    before = {c.key: getattr(j, c.key) for c in Job.__table__.columns}
    with pytest.raises(IllegalTransition, match=refusal):
        move(j)
    assert {c.key: getattr(j, c.key) for c in Job.__table__.columns} == before


def test_is_run_tells_the_dispatcher_whether_its_run_still_counts():
    assert job(JobStatus.RUNNING, attempts=2).is_run(2)
    assert not job(JobStatus.RUNNING, attempts=3).is_run(2)  # re-queued and claimed again
    assert not job(JobStatus.DISMISSED, attempts=2).is_run(2)


@pytest.fixture
def session():
    engine = create_engine("sqlite://")
    Base.metadata.create_all(engine)
    with Session(engine) as s:
        yield s
    engine.dispose()


def stored_job(session: Session, status: JobStatus) -> int:
    row = Job(
        mission_id=1, window_id=1, path_choice_id=1, method="fast", inputs_hash="0" * 64,
        spec={}, status=status, created_at=NOW,
    )  # fmt: skip
    session.add(row)
    session.commit()
    return row.id


def test_claim_takes_an_accepted_job_once(session):
    job_id = stored_job(session, JobStatus.ACCEPTED)
    claimed = Job.claim(session, job_id, worker="a:1", now=NOW, lease_until=NOW + timedelta(1))
    assert claimed is not None and claimed.id == job_id
    assert (claimed.status, claimed.attempts, claimed.worker) == ("running", 1, "a:1")
    assert claimed.started_at == NOW and claimed.progress == 0
    session.commit()
    again = Job.claim(session, job_id, worker="b:2", now=NOW, lease_until=NOW + timedelta(1))
    assert again is None  # a second dispatcher finds it taken
    session.expire_all()
    assert (session.get(Job, job_id).worker, session.get(Job, job_id).attempts) == ("a:1", 1)


@pytest.mark.parametrize(
    "status", [JobStatus.RUNNING, JobStatus.SUCCESSFUL, JobStatus.FAILED, JobStatus.DISMISSED]
)
def test_claim_leaves_jobs_that_are_not_accepted(session, status):
    job_id = stored_job(session, status)
    assert Job.claim(session, job_id, worker="a:1", now=NOW, lease_until=NOW) is None
    session.expire_all()
    assert session.get(Job, job_id).status == status
