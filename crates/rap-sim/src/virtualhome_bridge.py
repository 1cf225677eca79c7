"""rap's bridge to VirtualHome's evolving-graph executor, as EAI (eai-eval 1.0.5) ships it.

One JSON request a line on stdin, one JSON answer a line on stdout, for as long as stdin
stays open: rap starts this once per run, not once per step. Every answer has "ok"; a
request that fails answers {"ok": false, "error": "..."} and the process goes on.

Requests:
  {"op": "hello"}                      -> the executor's version and the number of tasks
  {"op": "tasks"}                      -> every task's id and activity name
  {"op": "task", "id": "27_2"}         -> the task: scene, goal (ids and words), reference
  {"op": "execute", "id": "27_2", "script": ["[WALK] <sink> (42)", ...]}
                                       -> each line's outcome, executable, goal met

Scoring follows EAI's own evaluator (evaluation/action_sequencing/scripts/
evaluate_results.py): the same executor calls, the same error codes (a step whose effect
already holds is an additional step and the plan goes on), the same goal check
(scene_evaluate_wID), so that a row of ours stands beside their leaderboard.
"""

import contextlib
import io
import json
import logging
import os
import sys

logging.disable(logging.CRITICAL)

# The executor prints as it goes; stdout is our channel, so its prints go to stderr.
_out = sys.stdout
sys.stdout = sys.stderr

import virtualhome_eval  # noqa: E402
from virtualhome_eval.simulation.evolving_graph import eval_utils  # noqa: E402
from virtualhome_eval.simulation.evolving_graph import utils  # noqa: E402
from virtualhome_eval.simulation.evolving_graph.checker import TemporalOrderChecker  # noqa: E402

ROOT = os.path.dirname(virtualhome_eval.__file__)
DATA = os.path.join(ROOT, "dataset", "programs_processed_precond_nograb_morepreconds")
RESOURCES = os.path.join(ROOT, "resources", "virtualhome")
CHARACTER = 65
ERRORS = {
    0: "wrong_order",
    1: "missing_step",
    2: "affordance",
    3: "unseen_object",
    4: "additional_step",
    5: "unknown",
}

with open(os.path.join(RESOURCES, "task_state_LTL_formula_accurate.json")) as f:
    GOALS = json.load(f)["scene_1"]
with open(os.path.join(RESOURCES, "id2task.json")) as f:
    ID2TASK = json.load(f)

PROPERTIES = utils.load_properties_data()
PLACING = utils.load_object_placing()
NAMES = utils.load_name_equivalence()
_planners = {}


def planner(task_id):
    """The task's planner (scene, executor), built once and reset for each plan."""
    if task_id not in ID2TASK:
        raise KeyError(f"there is no VirtualHome task {task_id!r}")
    if task_id not in _planners:
        _planners[task_id] = eval_utils.construct_planner(
            NAMES, PROPERTIES, PLACING, scenegraph_id=1, script_id=task_id, dataset_root=DATA
        )
    return _planners[task_id]


def goals(task_id):
    """EAI's goal conditions of a task: node states, edges, actions (deduplicated as EAI does)."""
    vh = GOALS[ID2TASK[task_id]][task_id]["vh_goal"]
    nodes = [g for g in vh["goal"] if "state" in g]
    edges = [g for g in vh["goal"] if "relation_type" in g]
    return (
        eval_utils.remove_duplicate_dicts(nodes),
        eval_utils.remove_duplicate_dicts(edges),
        sorted(set(vh["actions"])),
    )


def node_json(node, edges, names):
    """One scene object: what it is, its states, and where it is (room, inside, on)."""
    rel = {"INSIDE": [], "ON": []}
    room = None
    for e in edges.get(node["id"], []):
        kind, to = e["relation_type"], e["to_id"]
        if kind == "INSIDE" and names[to][1] == "Rooms":
            room = names[to][0]
        elif kind in rel:
            rel[kind].append({"name": names[to][0], "id": to})
    return {
        "id": node["id"],
        "name": node["class_name"],
        "category": node.get("category"),
        "properties": node.get("properties", []),
        "states": node.get("states", []),
        "room": room,
        "inside": rel["INSIDE"],
        "on": rel["ON"],
    }


def task(task_id):
    mp, relevant, reference, name, description = planner(task_id)
    nodes, edges, actions = goals(task_id)
    _, _, node_text, edge_text, action_text, relevant_name_to_id = mp.get_symbolic_goal_nl(
        nodes, edges, action_goals=actions
    )
    init = mp.init_state.to_dict()
    names = {n["id"]: (n["class_name"], n.get("category")) for n in init["nodes"]}
    by_from = {}
    for e in init["edges"]:
        by_from.setdefault(e["from_id"], []).append(e)
    listed = sorted(set(relevant_name_to_id.values()))
    gold = eval_utils.scene_evaluate_wID(mp.final_state_dict, nodes, edges, CHARACTER)
    return {
        "id": task_id,
        "name": ID2TASK[task_id],
        "title": name.strip(),
        "description": description.strip(),
        "objects": [node_json(n, by_from, names) for n in init["nodes"]],
        "listed": listed,
        "goal": {
            "nodes": [{"id": g["id"], "name": g["class_name"], "state": g["state"]} for g in nodes],
            "edges": [
                {
                    "from_id": g["from_id"],
                    "from": names.get(g["from_id"], (str(g["from_id"]),))[0],
                    "relation": g["relation_type"],
                    "to_id": g["to_id"],
                    "to": names.get(g["to_id"], (str(g["to_id"]),))[0],
                }
                for g in edges
            ],
            "actions": actions,
            "text": {"nodes": node_text, "edges": edge_text, "actions": action_text},
        },
        "reference": list(reference),
        "reference_reaches_goal": bool(gold[3]),
    }


def holds(state):
    """What the character holds after a step: right hand, left hand (object ids or null)."""
    right = left = None
    for e in state["edges"]:
        if e["from_id"] == CHARACTER and e["relation_type"] == "HOLDS_RH":
            right = e["to_id"]
        elif e["from_id"] == CHARACTER and e["relation_type"] == "HOLDS_LH":
            left = e["to_id"]
    return {"right": right, "left": left}


def around(mp, line):
    """The world when a step failed, a line each: where the character is, what it is
    close to and holds, and the failed step's objects (states, where they are)."""
    state = mp.env_state.to_dict()
    names = {n["id"]: n for n in state["nodes"]}
    def label(i):
        n = names.get(i)
        return f"{n['class_name']} ({i})" if n else f"({i})"
    lines = []
    rooms = [e["to_id"] for e in state["edges"] if e["from_id"] == CHARACTER and e["relation_type"] == "INSIDE"
             and names.get(e["to_id"], {}).get("category") == "Rooms"]
    if rooms:
        lines.append("the character is in the " + ", ".join(label(r) for r in rooms))
    close = sorted({e["to_id"] for e in state["edges"] if e["from_id"] == CHARACTER and e["relation_type"] == "CLOSE"})
    if close:
        shown = [label(i) for i in close[:12]]
        more = f" and {len(close) - 12} more" if len(close) > 12 else ""
        lines.append("the character is close to " + ", ".join(shown) + more)
    hands = holds(state)
    lines.append("right hand: " + (label(hands["right"]) if hands["right"] else "empty")
                 + "; left hand: " + (label(hands["left"]) if hands["left"] else "empty"))
    import re
    for _, ident in re.findall(r"<([^>]+)>\s*\((\d+)\)", line):
        i = int(ident)
        n = names.get(i)
        if n is None:
            lines.append(f"there is no object {i} in the scene")
            continue
        where = [f"{e['relation_type'].lower()} {label(e['to_id'])}" for e in state["edges"]
                 if e["from_id"] == i and e["relation_type"] in ("INSIDE", "ON")]
        lines.append(f"{label(i)}: states {', '.join(n.get('states', [])) or 'none'}"
                     + (f"; {', '.join(where)}" if where else ""))
    return lines


def precondition(negate, pre):
    if "relation" in pre:
        text = f"{pre['relation']}({pre['from_id']}, {pre['to_id']})"
    else:
        text = f"{pre['state']}({pre['id']})"
    return f"not {text}" if negate else text


def execute(task_id, script):
    """Runs the lines from the task's initial state as EAI's evaluator does."""
    mp, _, _, _, _ = planner(task_id)
    nodes, edges, actions = goals(task_id)
    mp.reset()
    # EAI's evaluator deep-copies every state and the whole history at each step; to_dict
    # already builds new dicts and the order checker only reads them, so we keep them as
    # they are (the same results, a third of the time).
    history = [mp.env_state.to_dict()]
    done = []
    steps = []
    failed = None
    for index, line in enumerate(script):
        try:
            ok, info = mp.my_execute_primitive_action_eval(line)
        except Exception as exc:  # a line the executor cannot parse: EAI's parsing error
            steps.append({"line": line, "ok": False, "error_type": "parsing", "message": str(exc) or type(exc).__name__, "missing": []})
            failed = index
            break
        if ok:
            done.append(line)
            state = mp.env_state.to_dict()
            history.append(state)
            steps.append({"line": line, "ok": True, "holds": holds(state)})
            continue
        checked = TemporalOrderChecker(info, history).run_checker()
        code = checked.get_error_type()
        step = {
            "line": line,
            "ok": code == 4,
            "error_type": ERRORS.get(code, "unknown"),
            "message": info.get_error_string(),
            "missing": [precondition(n, p) for n, p in info.missing_preconds],
        }
        if code == 4:
            step["holds"] = holds(mp.env_state.to_dict())
        steps.append(step)
        if code != 4:
            failed = index
            step["state"] = around(mp, line)
            break
    final = mp.env_state.to_dict()
    eai = eval_utils.scene_evaluate_wID(final, nodes, edges, CHARACTER, action_seq=done, action_goals=actions)
    names = mp.id_to_name
    # EAI's own check stops counting edges at the first one met (a `break` in
    # scene_evaluate_wID), so a task with two relation goals never succeeds there; EAI
    # leaves such tasks out of its scores. Our goal check counts every condition; on
    # the tasks EAI scores, both agree.
    have_states = {n["id"]: set(n.get("states", [])) for n in final["nodes"]}
    have_edges = {(e["from_id"], e["relation_type"], e["to_id"]) for e in final["edges"]}
    unmet = [f"{g['class_name']} ({g['id']}) is {g['state']}" for g in nodes
             if g["state"] not in have_states.get(g["id"], set())]
    unmet += [
        f"{names.get(g['from_id'], g['from_id'])} ({g['from_id']}) is {g['relation_type']} "
        f"{names.get(g['to_id'], g['to_id'])} ({g['to_id']})"
        for g in edges if (g["from_id"], g["relation_type"], g["to_id"]) not in have_edges
    ]
    met_actions = eai[2] if actions else 0
    unmet += [f"the plan does {a.replace('|', ' or ')}" for a in eai[6]]
    total = len(nodes) + len(edges) + len(actions)
    ran = failed is None and len(script) > 0
    return {
        "executable": ran,
        "failed_step": failed,
        "steps": steps,
        "goal_success": ran and not unmet,
        "eai_goal_success": ran and bool(eai[3]),
        "goal": {"met": total - len(unmet), "total": total, "unmet": unmet, "met_actions": met_actions},
    }


def answer(request):
    op = request.get("op")
    if op == "hello":
        return {"version": "eai-eval 1.0.5", "tasks": len(ID2TASK)}
    if op == "tasks":
        return {"tasks": [{"id": k, "name": v} for k, v in ID2TASK.items()]}
    if op == "task":
        return {"task": task(str(request["id"]))}
    if op == "execute":
        return execute(str(request["id"]), [str(s) for s in request.get("script", [])])
    raise ValueError(f"unknown request {op!r}")


def main():
    for raw in sys.stdin:
        if not raw.strip():
            continue
        try:
            reply = {"ok": True, **answer(json.loads(raw))}
        except KeyError as exc:
            reply = {"ok": False, "error": str(exc.args[0]) if exc.args else "missing field"}
        except Exception as exc:  # one bad request must not end the run
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        with contextlib.redirect_stdout(io.StringIO()):
            text = json.dumps(reply)
        _out.write(text + "\n")
        _out.flush()


if __name__ == "__main__":
    main()
