"""Who may do what on the bus: the roles' permissions over the topic registry, and the Zenoh access rules made
from them (``deploy/zenoh/access.json5``, loaded by every TLS router; see :mod:`bikvil_shared.tls`).

A role is a certificate common name (:mod:`bikvil_shared.pki`). Each role lists, per verb, the topics of
:mod:`bikvil_shared.topics` it may use:

- ``put``   publish on the topic's keys;
- ``sub``   subscribe to them (and receive what is published there);
- ``serve`` declare a queryable there (receive queries, send replies);
- ``query`` send queries there (and receive replies).

Placeholders bound to the subject: ``{service}`` is the role itself (a service reports progress and announces
liveliness only under its own name) and ``{operator}`` is the subject's operator name (its CN; the console in
ingest commands as ``console``), so a certificate can command the controller and send heartbeats only under its
own name. Every other placeholder is a wildcard. Everything not allowed is denied (``default_permission:
deny``): a role cannot put a key it only subscribes to, and a topic nobody lists cannot be used at all.

:func:`rules` raises when a topic of the registry is in no role's table, and a test compares
``deploy/zenoh/access.json5`` with :func:`render`, so the rules cannot drift from the keys:

    python -m bikvil_shared.access > deploy/zenoh/access.json5          # after changing topics or roles
    python -m bikvil_shared.access --operator operator-alice > my.json5  # more operators, one per CN
"""
from __future__ import annotations

import argparse
import json
import sys

from . import topics

PUT, SUB, SERVE, QUERY = "put", "sub", "serve", "query"
EVERY = "*"   #: in a role's table: every topic

#: role → verb → topic names (of topics.TOPICS) or EVERY
ROLES: dict[str, dict[str, tuple[str, ...]]] = {
    "ingest": {PUT: ("DEMO_STATUS", "DEMO_FRAMES", "DEMO_HANDS", "DEMO_TRAJECTORY", "PROGRESS",
                     "CONTROLLER_HEARTBEAT"),   # the console's heartbeat while a page holds the lease
               SUB: ("DEMO_OBJECTS", "DEMO_HANDS", "DEMO_STATUS", "TASK_MODEL", "PROGRESS", "CONTROLLER_STATE",
                     "CONTROLLER_SCENE"),
               SERVE: ("INGEST_UPLOAD", "INGEST_RECONCILE", "SERVICE_STATUS"),
               # the web console (in ingest) shows graphs, asks tracking for new scenes and operates the robot
               # as operator "console"
               QUERY: ("TASK_MODEL", "TASK_GRAPH", "SCENE_PERCEIVE", "CONTROLLER_CMD", "LEARNER_DEMO",
                       "SERVICE_STATUS")},
    "tracking": {PUT: ("DEMO_OBJECTS", "DEMO_STATUS", "PROGRESS"), SUB: ("DEMO_FRAMES", "DEMO_HANDS"),
                 SERVE: ("SCENE_PERCEIVE", "SERVICE_STATUS")},
    "handpose": {PUT: ("DEMO_HANDS", "DEMO_STATUS", "PROGRESS"), SUB: ("DEMO_FRAMES",), SERVE: ("SERVICE_STATUS",)},
    "learner": {PUT: ("TASK_MODEL", "DEMO_STATUS", "PROGRESS"), SUB: ("DEMO_TRAJECTORY",),
                SERVE: ("TASK_MODEL", "TASK_GRAPH", "LEARNER_DEMO", "SERVICE_STATUS"), QUERY: ("INGEST_RECONCILE",)},
    "controller": {PUT: ("CONTROLLER_STATE", "CONTROLLER_SCENE", "ROBOT_JOINT_TARGETS", "PROGRESS"),
                   SUB: ("TASK_MODEL", "CONTROLLER_HEARTBEAT", "ROBOT_JOINT_STATES"),
                   SERVE: ("CONTROLLER_CMD", "SERVICE_STATUS"), QUERY: ("TASK_MODEL",)},
    "recorder": {SUB: (EVERY,)},
    "foxglove": {SUB: (EVERY,)},      # the live Foxglove view (read-only)
    "bridge": {PUT: ("ROBOT_JOINT_STATES",), SUB: ("ROBOT_JOINT_TARGETS",)},
    "operator": {PUT: ("CONTROLLER_HEARTBEAT",), SUB: (EVERY,),
                 QUERY: ("INGEST_UPLOAD", "TASK_MODEL", "TASK_GRAPH", "SCENE_PERCEIVE", "CONTROLLER_CMD",
                         "SERVICE_STATUS")},
    "viewer": {SUB: ("TASK_MODEL",), QUERY: ("TASK_MODEL", "TASK_GRAPH")},
}
#: operator names of roles that command the controller but are not operators themselves
OPERATOR_NAME = {"ingest": "console"}
#: roles whose certificates may mesh routers (everything passes between routers; each enforces its own links)
ROUTER = "router"

#: Zenoh message kinds per verb: (messages, flow) pairs; ingress = sent by the subject, egress = sent to it
_MESSAGES = {PUT: [(("put",), "ingress")],
             SUB: [(("declare_subscriber",), "ingress"), (("put",), "egress")],
             SERVE: [(("declare_queryable", "reply"), "ingress"), (("query",), "egress")],
             QUERY: [(("query",), "ingress"), (("reply",), "egress")]}
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
                "declare_liveliness_subscriber", "liveliness_query")


def _key(topic: topics.Topic, verb: str, role: str, operator: str) -> str:
    """The rule's key expression: wildcards but for the placeholders bound to the subject when it sends."""
    bound = {}
    if verb in (PUT, QUERY):
        if "service" in topic.names:
            bound["service"] = role
        if "operator" in topic.names:
            bound["operator"] = operator
    return str(topic.all(**bound))


def _topics(names: tuple[str, ...]) -> list[topics.Topic]:
    if EVERY in names:
        return []
    unknown = [n for n in names if n not in topics.TOPICS]
    if unknown:
        raise ValueError(f"access: unknown topics {unknown} (not in bikvil_shared.topics.TOPICS)")
    return [topics.TOPICS[n] for n in names]


def check_coverage() -> None:
    """ValueError naming every topic no role sends on (nobody could use it) or nobody listens to."""
    sent, heard = set(), set()
    for table in ROLES.values():
        for verb, names in table.items():
            (sent if verb in (PUT, SERVE) else heard).update(names)
    missing = [n for n in topics.TOPICS if n != "ALIVE" and n not in sent]
    if missing:
        raise ValueError(f"access: topics {missing} are in no role's put/serve list (shared/bikvil_shared/"
                         "access.py ROLES): decide who may send there")


def _role_rules(role: str, cn: str) -> list[dict]:
    operator = OPERATOR_NAME.get(role, cn)
    out = []
    for verb, names in ROLES[role].items():
        for messages, flow in _MESSAGES[verb]:
            if verb == PUT and role == "recorder":
                continue
            keys = ([topics.EVERYTHING] if EVERY in names else
                    sorted({_key(t, verb, role, operator) for t in _topics(names) if t.type is not None}))
            out.append({"id": f"{cn}:{verb}:{flow}:{'+'.join(messages)}", "permission": "allow",
                        "flows": [flow], "messages": list(messages), "key_exprs": keys})
    alive = topics.ALIVE
    out.append({"id": f"{cn}:alive:announce", "permission": "allow", "flows": ["ingress"],
                "messages": ["liveliness_token"], "key_exprs": [str(alive.all(service=role))]})
    return out


def _common_rules() -> list[dict]:
    """What every authenticated node may do: watch liveliness, learn where subscribers and queryables are."""
    return [{"id": "any:alive:watch", "permission": "allow", "flows": ["ingress"],
             "messages": ["declare_liveliness_subscriber", "liveliness_query"], "key_exprs": [str(topics.ALIVE.all()),
                                                                                              f"{topics.ROOT}/alive/**"]},
            {"id": "any:alive:see", "permission": "allow", "flows": ["egress"],
             "messages": ["liveliness_token", "reply"], "key_exprs": [f"{topics.ROOT}/alive/**"]},
            {"id": "any:declarations", "permission": "allow", "flows": ["egress"],
             "messages": ["declare_subscriber", "declare_queryable"], "key_exprs": [topics.EVERYTHING]}]


def rules(operators: tuple[str, ...] = ("operator",)) -> dict:
    """The ``access_control`` section: a subject per role (CN = role; one per operator name), deny by default."""
    check_coverage()
    for op in operators:
        topics.check_name("operator", op)
    subjects, policies, all_rules = [], [], _common_rules()
    cns = {role: (operators if role == "operator" else (role,)) for role in ROLES}
    every = []
    for role, names in cns.items():
        for cn in names:
            subjects.append({"id": cn, "cert_common_names": [cn], "link_protocols": ["tls"]})
            rs = _role_rules(role, cn)
            all_rules += rs
            policies.append({"id": cn, "rules": [r["id"] for r in rs], "subjects": [cn]})
            every.append(cn)
    subjects.append({"id": ROUTER, "cert_common_names": [ROUTER], "link_protocols": ["tls"]})
    all_rules.append({"id": "router:mesh", "permission": "allow", "flows": ["ingress", "egress"],
                      "messages": list(ALL_MESSAGES), "key_exprs": [topics.EVERYTHING]})
    policies.append({"id": ROUTER, "rules": ["router:mesh"], "subjects": [ROUTER]})
    policies.append({"id": "everyone", "rules": [r["id"] for r in _common_rules()], "subjects": every})
    return {"enabled": True, "default_permission": "deny", "rules": all_rules, "subjects": subjects,
            "policies": policies}


HEADER = ("// bikvil's Zenoh access rules: generated by `python -m bikvil_shared.access` from the topic registry\n"
          "// (shared/bikvil_shared/topics.py) and the roles (shared/bikvil_shared/access.py). Do not edit: a test\n"
          "// fails when this file and the generator disagree. Subjects are certificate common names.\n")


def render(operators: tuple[str, ...] = ("operator",)) -> str:
    """The rules file: a Zenoh config fragment ``{"access_control": {...}}`` (json5)."""
    ac = rules(operators)
    line = lambda x: json.dumps(x, separators=(", ", ": "))  # noqa: E731 - one rule, subject or policy a line
    parts = [f' "{k}": {json.dumps(ac[k])}' for k in ("enabled", "default_permission")]
    for k in ("rules", "subjects", "policies"):
        parts.append(f' "{k}": [\n' + ",\n".join("  " + line(x) for x in ac[k]) + "\n ]")
    return HEADER + '{"access_control": {\n' + ",\n".join(parts) + "\n}}\n"


def parse_rules_file(text: str) -> dict:
    """The ``access_control`` dict of a rules file (``//`` comment lines, then JSON)."""
    body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
    try:
        data = json.loads(body)
    except json.JSONDecodeError as e:
        raise ValueError(f"not a rules file written by bikvil_shared.access ({e})") from None
    ac = data.get("access_control") if isinstance(data, dict) else None
    if not isinstance(ac, dict) or not ac.get("enabled"):
        raise ValueError("no enabled access_control section")
    return ac


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bikvil_shared.access", description="print the Zenoh access rules")
    ap.add_argument("--operator", action="append", default=[], help="operator names (certificate CNs)")
    a = ap.parse_args(argv)
    sys.stdout.write(render(tuple(a.operator) or ("operator",)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
