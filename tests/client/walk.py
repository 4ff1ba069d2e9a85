"""Uses the Python client generated from velopace's OpenAPI document as an
app developer would: typed models in, typed models out. Arguments: the
directory holding the generated `velopace_client` package, the base URL
and an API key. Exits non-zero on the first answer that is not as
documented."""

import sys

sys.path.insert(0, sys.argv[1])
base_url, key = sys.argv[2], sys.argv[3]

from velopace_client import AuthenticatedClient  # noqa: E402
from velopace_client.api.default import (  # noqa: E402
    get_v1_courses,
    post_v1_courses,
    get_v1_plans,
    get_v1_plans_id,
    get_v1_plans_id_cues,
    post_v1_plans,
    post_v1_riders,
)
from velopace_client.models import (  # noqa: E402
    Course,
    CourseBody,
    PointDoc,
    CueSchedule,
    LimitsDoc,
    OptionsDoc,
    Plan,
    PlanList,
    PlanRequestBody,
    Problem,
    Rider,
    RiderBody,
    RiderDoc,
    SegmentDoc,
    CourseDoc,
    StoredCourse,
    StoredPlan,
)


def name(v):
    """An enum member's wire value (or a literal string's)."""
    return getattr(v, "value", v)


client = AuthenticatedClient(base_url=base_url, token=key, raise_on_unexpected_status=True)

rider = post_v1_riders.sync(
    client=client,
    body=RiderBody(name="Ana", rider=RiderDoc(mass_kg=72.0, cda_m2=0.235), limits=LimitsDoc(mean_power_w=250.0, max_power_w=400.0)),
)
assert isinstance(rider, Rider), rider
assert rider.limits.mean_power_w == 250.0, rider

courses = get_v1_courses.sync(client=client)
research = next(c for c in courses.courses if c.name == "research-10km")
assert research.summary.distance_m == 10000.0, research.summary

# A course uploaded from track points (positions and elevations, as a GPS
# file holds them): 2 km north from 45° N, climbing 20 m.
points = [PointDoc(lat=45.0 + i * 0.0009, lon=13.0, ele_m=100.0 + 0.2 * i) for i in range(21)]
uploaded = post_v1_courses.sync(client=client, body=CourseBody(name="Uploaded", course=CourseDoc(points=points)))
assert isinstance(uploaded, Course), uploaded
assert abs(uploaded.summary.distance_m - 2001.5) < 5, uploaded.summary
hilly = post_v1_plans.sync(
    client=client,
    body=PlanRequestBody(rider_id=rider.id, course=StoredCourse(course_id=uploaded.id), options=OptionsDoc(include_profile=False)),
)
assert isinstance(hilly, Plan) and hilly.solver.converged, hilly
assert len(hilly.intervals) == 26, len(hilly.intervals)

made = post_v1_plans.sync_detailed(
    client=client,
    body=PlanRequestBody(rider_id=rider.id, course=StoredCourse(course_id=research.id), options=OptionsDoc(include_profile=False)),
)
assert made.status_code == 201, made
plan = made.parsed
assert isinstance(plan, Plan), plan
assert plan.solver.converged and name(plan.solver.termination) == "converged", plan.solver
assert plan.summary.mean_power_w <= 250.0 + 1e-6, plan.summary
assert all(c.satisfied for c in plan.limits), plan.limits
assert len(plan.intervals) == 125 and plan.intervals[-1].end_m == 10000.0
assert {name(b.strategy) for b in plan.baselines} == {"constant", "steady_speed"}
assert all(b.time_saved_s > 0 for b in plan.baselines), plan.baselines

plan_id = made.headers["location"].rsplit("/", 1)[-1]
stored = get_v1_plans_id.sync(client=client, id=plan_id)
assert isinstance(stored, StoredPlan), stored
assert stored.rider_id == rider.id and stored.course_id == research.id
assert stored.predicted_time_s == plan.predicted_time_s

listed = get_v1_plans.sync(client=client, rider_id=rider.id)
assert isinstance(listed, PlanList) and len(listed.plans) == 2, listed
on_research = get_v1_plans.sync(client=client, rider_id=rider.id, course_id=research.id)
assert [p.id for p in on_research.plans] == [plan_id], on_research

cues = get_v1_plans_id_cues.sync(client=client, id=plan_id)
assert isinstance(cues, CueSchedule) and cues.cues, cues
assert all(0 <= c.announce_at_m <= c.start_m for c in cues.cues)

refused = post_v1_plans.sync_detailed(
    client=client,
    body=PlanRequestBody(
        rider=RiderDoc(mass_kg=-80.0, cda_m2=0.25),
        course=CourseDoc(segments=[SegmentDoc(length_m=1000.0, grade=0.0)]),
        limits=LimitsDoc(mean_power_w=250.0),
    ),
)
assert refused.status_code == 422, refused
assert isinstance(refused.parsed, Problem) and refused.parsed.pointer == "/rider/mass_kg", refused.parsed
print("ok")
