"""The typed topic registry: keys built, wildcarded and parsed in one place; the bus takes Topic objects."""
import pytest

from bikvil_proto import Ack, Progress
from bikvil_proto.perception import HandTracks
from bikvil_shared import topics
from bikvil_shared.bus import check_type
from helpers import wait_for


def test_key_all_parse_round_trip():
    k = topics.DEMO_FRAMES.key(task="pour", demo="d-1.a")
    assert k == "bikvil/demo/pour/d-1.a/frames" and k.topic is topics.DEMO_FRAMES
    assert topics.DEMO_FRAMES.all() == "bikvil/demo/*/*/frames"
    assert topics.DEMO_FRAMES.all(task="pour") == "bikvil/demo/pour/*/frames"
    assert topics.DEMO_FRAMES.parse(k) == {"task": "pour", "demo": "d-1.a"}
    assert topics.PROGRESS.parse("bikvil/progress/tracking/pour/d1") == {"service": "tracking", "task": "pour",
                                                                          "job": "d1"}
    assert topics.INGEST_UPLOAD.key() == "bikvil/ingest/upload"
    for t in topics.TOPICS.values():  # every pattern parses its own keys
        names = {n: f"n{i}" for i, n in enumerate(t.names)}
        assert t.parse(t.key(**names)) == names


@pytest.mark.parametrize("names", [{"task": "a/b", "demo": "d"}, {"task": "*", "demo": "d"}, {"task": "", "demo": "d"},
                                   {"task": "x" * 129, "demo": "d"}, {"task": "a"}, {"task": "a", "demo": "d", "x": "1"}])
def test_key_refuses_bad_names(names):
    with pytest.raises(ValueError):
        topics.DEMO_FRAMES.key(**names)


@pytest.mark.parametrize("key", ["bikvil/demo/pour/d1/hands", "bikvil/demo/pour/frames", "bikvil/demo/p/d/x/frames",
                                 "other/demo/p/d/frames", "bikvil/demo/*/d/frames"])
def test_parse_refuses_other_keys(key):
    with pytest.raises(ValueError):
        topics.DEMO_FRAMES.parse(key)


def test_all_refuses_unknown_placeholder():
    with pytest.raises(ValueError, match="no placeholder"):
        topics.DEMO_FRAMES.all(robot="r")


def test_put_checks_the_topic_type():
    check_type(topics.PROGRESS.key(service="s", task="t", job="j"), Progress(job="j", stage="s", done=0, total=1))
    check_type("bikvil/any/string", Ack())                      # a plain string key is not checked
    with pytest.raises(TypeError, match="carries HandTracks"):
        check_type(topics.DEMO_HANDS.key(task="t", demo="d"), Ack())


def test_bus_subscribes_to_a_topic_with_its_type(make_bus):
    a, b = make_bus("a"), make_bus("b")
    got = []
    b.subscribe(topics.PROGRESS.all(service="unit"), lambda k, m: got.append((topics.PROGRESS.parse(k), m)))
    key = topics.PROGRESS.key(service="unit", task="t1", job="d1")
    a.put(key, b"junk")                                  # raw bytes are sent as they are (and rejected)
    assert wait_for(lambda: (a.put(key, Progress(job="d1", stage="s", done=1, total=2)), got)[1], timeout=10)
    names, msg = got[0]
    assert names == {"service": "unit", "task": "t1", "job": "d1"} and isinstance(msg, Progress)
    with pytest.raises(TypeError):
        a.put(key, Ack())


def test_request_all_gets_every_service_status(make_bus):
    """A wildcard query answered by several queryables returns each reply (the queryables answer on the query's
    key, so a consolidating get kept one of them: ingest's /metrics showed a single other service)."""
    from bikvil_proto.common import ServiceStatus
    from bikvil_shared.metrics import Metrics

    asker = make_bus("asker")
    for name in ("tracking", "learner", "handpose"):
        m = Metrics(name, f"{name}-1")
        m.observe("stage", 0.5)
        m.serve(make_bus(name))
    want = {"tracking", "learner", "handpose"}
    got: set = set()

    def poll():
        got.update(s.service for s in asker.request_all(topics.SERVICE_STATUS.all(), timeout=1.0)
                   if isinstance(s, ServiceStatus))
        return want <= got
    assert wait_for(poll, timeout=15), got
    one = [s for s in asker.request_all(topics.SERVICE_STATUS.all(), timeout=2.0) if isinstance(s, ServiceStatus)]
    assert want <= {s.service for s in one}, [s.service for s in one]   # all of them in a single query


def test_main_job_sums_the_stage_seconds_of_every_instance(make_bus):
    """bench_pipeline's breakdown: the stage latencies of all services' statuses, summed per service and stage."""
    from bikvil_cli.mainjob import stage_seconds
    from bikvil_shared.metrics import Metrics, observe_stages

    for inst, sec in (("tracking-1", 1.5), ("tracking-2", 2.0)):
        b = make_bus("tracking")
        m = Metrics("tracking", inst, b)
        m.serve(b)
        b.metrics = m
        observe_stages(b, {"masks": sec, "flow": 0.25})
    asker = make_bus("asker")
    want = {"tracking_masks_s": 3.5, "tracking_flow_s": 0.5}
    assert wait_for(lambda: stage_seconds(asker) == want, timeout=15), stage_seconds(asker)
