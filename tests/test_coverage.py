"""Survey planning: polygon split, lawn-mower lanes from the camera footprint, photo points, visit order,
coverage check, validation."""

import math

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.coverage import (
    CameraSpec,
    SurveySpec,
    coverage_fraction,
    geodetic_to_ned_polygon,
    lane_heading,
    plan_survey,
    split_polygon,
    survey_polygon,
)

ORIGIN = (32.0260, 35.8760, 1000.0)  # (lat, lon, alt): an arbitrary site


def _site_latlon():
    """An irregular pentagon of about 87,000 m² (the paper's survey area) given in lat/lon."""
    ne = np.array([[20.0, 10.0], [300.0, -15.0], [345.0, 170.0], [150.0, 290.0], [-20.0, 230.0]]) * 1.0318
    lat = ORIGIN[0] + ne[:, 0] / 111_000.0
    lon = ORIGIN[1] + ne[:, 1] / (111_000.0 * math.cos(math.radians(ORIGIN[0])))
    return np.column_stack([lat, lon])


@pytest.fixture(scope="module")
def site():
    return geodetic_to_ned_polygon(_site_latlon(), ORIGIN)


@pytest.fixture(scope="module")
def spec():
    return SurveySpec(altitude_m=60.0, camera=CameraSpec(73.7, 53.1), side_overlap=0.2, forward_overlap=0.2)


LAUNCH_3 = np.array([[-40.0, 90.0, 0.0], [-40.0, 100.0, 0.0], [-40.0, 110.0, 0.0]])


def test_geodetic_conversion_is_metric():
    ne = geodetic_to_ned_polygon([[ORIGIN[0] + 0.001, ORIGIN[1]], [ORIGIN[0], ORIGIN[1] + 0.001],
                                  [ORIGIN[0], ORIGIN[1]]], ORIGIN)
    assert ne[0, 0] == pytest.approx(110.9, abs=0.3) and abs(ne[0, 1]) < 1e-6
    assert ne[1, 1] == pytest.approx(111.32 * math.cos(math.radians(ORIGIN[0])) * 1000 * 0.001, rel=3e-3)
    np.testing.assert_allclose(ne[2], 0.0, atol=1e-9)


def test_site_is_about_87000_m2(site):
    assert survey_polygon(site).area == pytest.approx(87_000, rel=0.02)


def test_split_in_three_gives_equal_areas_that_tile_the_polygon(site):
    poly = survey_polygon(site)
    heading = lane_heading(poly)
    parts = split_polygon(poly, [1, 1, 1], heading)
    areas = np.array([p.area for p in parts])
    np.testing.assert_allclose(areas, poly.area / 3, rtol=0.01)
    assert areas.sum() == pytest.approx(poly.area, rel=1e-9)
    for a in range(3):
        for b in range(a + 1, 3):
            assert parts[a].intersection(parts[b]).area < 1e-6 * poly.area
    # the cuts are parallel to the lanes: in the lane frame each part is a band of the sweep axis
    c, s = math.cos(heading), math.sin(heading)
    across = [sorted(-s * x + c * y for x, y in p.exterior.coords) for p in parts]
    assert across[0][-1] <= across[1][0] + 1e-6 and across[1][-1] <= across[2][0] + 1e-6


@pytest.mark.parametrize("k", [1, 3])
def test_photos_cover_the_whole_polygon(site, spec, k):
    plan = plan_survey(site, LAUNCH_3[:k], spec)
    assert plan.coverage_fraction() >= 1.0 - 1e-9
    # every sampled point of the polygon lies in at least one footprint
    poly = plan.polygon
    rng = np.random.default_rng(2)
    xmin, ymin, xmax, ymax = poly.bounds
    pts = [Point(x, y) for x, y in zip(rng.uniform(xmin, xmax, 3000), rng.uniform(ymin, ymax, 3000))]
    inside = [p for p in pts if poly.contains(p)]
    assert len(inside) > 1000
    assert all(any(f.covers(p) for f in plan.footprints) for p in inside)


def test_photo_count_and_spacing_are_sensible(site, spec):
    plan = plan_survey(site, LAUNCH_3, spec)
    width, length = spec.footprint
    area = plan.polygon.area
    # at least the area over one footprint, at most a modest excess over the overlapped grid
    assert area / (width * length) <= plan.photos <= 1.6 * area / (spec.lane_spacing * spec.photo_spacing) + 6
    for d in plan.drones:
        pts = d.photo_points
        assert np.all(pts[:, 2] == -60.0)
        steps = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
        # along a lane photos are at most one photo spacing apart (longer steps are lane changes)
        along = steps[steps <= spec.photo_spacing + 1e-6]
        assert len(along) >= len(pts) - 2 * d.lanes
    # a camera with a wider view needs fewer photos
    wide = plan_survey(site, LAUNCH_3, SurveySpec(altitude_m=60.0, camera=CameraSpec(100.0, 80.0)))
    assert wide.photos < plan.photos and wide.coverage_fraction() >= 1.0 - 1e-9


def test_routes_start_and_end_above_launch_and_three_drones_are_faster(site, spec):
    one = plan_survey(site, LAUNCH_3[1:2], spec)
    three = plan_survey(site, LAUNCH_3, spec)
    for plan, launch in ((one, LAUNCH_3[1:2]), (three, LAUNCH_3)):
        for d, l in zip(plan.drones, launch):
            np.testing.assert_allclose(d.waypoints[0], [l[0], l[1], -60.0])
            np.testing.assert_allclose(d.waypoints[-1], [l[0], l[1], -60.0])
            assert np.all(d.waypoints[:, 2] == -60.0)
            seg = np.linalg.norm(np.diff(d.waypoints, axis=0), axis=1).sum()
            assert d.path_length_m == pytest.approx(seg)
    single = one.drones[0].path_length_m
    longest = max(d.path_length_m for d in three.drones)
    total = sum(d.path_length_m for d in three.drones)
    assert longest < 0.6 * single  # the team finishes in well under the single drone's time
    assert 0.7 * single < total < 1.6 * single  # the same lanes, plus two more transits
    assert three.drones[0].flight_time_s(10.0) == pytest.approx(three.drones[0].path_length_m / 10.0)


def test_visit_order_is_the_shortest_boustrophedon(site, spec):
    # launching from the far side of the area flips the order of the lanes
    near = plan_survey(site, [[-40.0, 100.0, 0.0]], spec).drones[0]
    far = plan_survey(site, [[400.0, 100.0, 0.0]], spec).drones[0]
    assert near.lanes == far.lanes
    np.testing.assert_allclose(np.sort(near.photo_points, axis=0), np.sort(far.photo_points, axis=0))
    start_near, start_far = near.waypoints[1, :2], far.waypoints[1, :2]
    assert np.linalg.norm(start_near - start_far) > 100.0  # they enter the area at opposite ends
    # each enters at the end nearer to its own launch point
    assert np.linalg.norm(start_near - (-40, 100)) < np.linalg.norm(start_far - (-40, 100))
    assert np.linalg.norm(start_far - (400, 100)) < np.linalg.norm(start_near - (400, 100))


def test_split_by_speed_gives_areas_proportional_to_speed(site, spec):
    speeds = [6.0, 12.0, 9.0]
    plan = plan_survey(site, LAUNCH_3, SurveySpec(altitude_m=60.0, split="speed"), speeds=speeds)
    areas = np.array([d.area_m2 for d in plan.drones])
    np.testing.assert_allclose(areas / areas.sum(), np.array(speeds) / sum(speeds), rtol=0.01)
    assert [d.drone for d in plan.drones] == [0, 1, 2]
    assert plan.coverage_fraction() >= 1.0 - 1e-9
    with pytest.raises(UserError, match="^speeds:"):
        plan_survey(site, LAUNCH_3, SurveySpec(altitude_m=60.0, split="speed"))


def test_lane_direction_follows_the_long_side_and_counts_lanes():
    # a 400 m × 100 m field turned 30° from north toward east
    h = math.radians(30.0)
    u, w = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
    rect = np.array([0 * u, 400 * u, 400 * u + 100 * w, 100 * w])
    poly = survey_polygon(rect)
    assert lane_heading(poly, "min_width") == pytest.approx(h)
    assert lane_heading(poly, "longest_side") == pytest.approx(h)
    spec = SurveySpec(altitude_m=40.0, side_overlap=0.3)
    plan = plan_survey(rect, [[0.0, 0.0, 0.0]], spec)
    width, _ = spec.footprint
    assert plan.drones[0].lanes == math.ceil((100.0 - width) / spec.lane_spacing) + 1
    assert plan.coverage_fraction() >= 1.0 - 1e-9


def test_non_convex_polygon_is_covered():
    l_shape = np.array([[0, 0], [300, 0], [300, 80], [80, 80], [80, 300], [0, 300]], float)
    plan = plan_survey(l_shape, [[-20.0, -20.0, 0.0], [-20.0, 0.0, 0.0]], SurveySpec(altitude_m=30.0))
    assert plan.coverage_fraction() >= 1.0 - 1e-9
    np.testing.assert_allclose([d.area_m2 for d in plan.drones], Polygon(l_shape).area / 2, rtol=0.01)


def test_coverage_fraction_sees_a_missing_photo(site, spec):
    plan = plan_survey(site, LAUNCH_3[:1], spec)
    fp = plan.footprints
    assert coverage_fraction(plan.polygon, fp[:5] + fp[6:]) < 0.999
    assert coverage_fraction(plan.polygon, []) == 0.0


@pytest.mark.parametrize("vertices, reason", [
    ([], "at least 3"),
    ([[0, 0], [1, 1]], "at least 3"),
    ([[0, 0], [1, 1], [2, 2]], "invalid|degenerate"),
    ([[0, 0], [10, 10], [10, 0], [0, 10]], "self-intersecting"),
    ([[0, 0], [10, 0], [float("nan"), 5]], "NaN"),
])
def test_bad_polygons_are_refused(vertices, reason):
    with pytest.raises(UserError, match=f"^polygon: .*({reason})"):
        plan_survey(vertices, [[0.0, 0.0, 0.0]], SurveySpec(altitude_m=50.0))


@pytest.mark.parametrize("kwargs, field", [
    (dict(altitude_m=0.0), "altitude_m"),
    (dict(altitude_m=-10.0), "altitude_m"),
    (dict(altitude_m=50.0, side_overlap=1.0), "side_overlap"),
    (dict(altitude_m=50.0, forward_overlap=-0.1), "forward_overlap"),
    (dict(altitude_m=50.0, sweep="diagonal"), "sweep"),
])
def test_bad_survey_specs_are_refused(kwargs, field):
    with pytest.raises(UserError, match=f"^{field}:"):
        SurveySpec(**kwargs)


def test_bad_camera_is_refused():
    with pytest.raises(UserError, match="^camera.hfov_deg:"):
        CameraSpec(hfov_deg=180.0)
