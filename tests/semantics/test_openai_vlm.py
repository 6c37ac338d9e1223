"""OpenAIVLM against a real HTTP server on 127.0.0.1, started by the test."""

import base64
import io
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from PIL import Image

from hint.semantics.grounder import GroundingError, QwenGrounder, QwenGrounderConfig
from hint.semantics.plan import SORTING_INVENTORY_SCHEMA, PlanError, TaskFamily
from hint.semantics.planner import VLMPlanner, VLMPlannerConfig
from hint.semantics.vlm import OpenAIVLM, VLMError, VLMTimeout, VLMUnavailable
from hint.types import Commitment, Role, TargetSource, View


class Server:
    """Answers POST /v1/chat/completions from a script of (status, text, delay_s)."""

    def __init__(self):
        self.script = []
        self.requests = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append((self.path, dict(self.headers), body))
                status, text, delay = outer.script.pop(0) if outer.script else (200, "[]", 0)
                time.sleep(delay)
                if status == 200:
                    payload = {"choices": [{"message": {"role": "assistant", "content": text}}]}
                else:
                    payload = {"error": text}
                data = json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and left

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


IMAGE = np.zeros((20, 40, 3), np.uint8)
IMAGE[5:10, 10:20] = (255, 0, 0)


def test_canned_completion_with_image_and_schema(server):
    server.script = [(200, '{"label": "mango", "category": "fruit"}', 0)]
    vlm = OpenAIVLM(base_url=server.url, model="qwen3-vl", api_key="k", backoff_s=0.0)
    schema = {"type": "object", "properties": {"label": {"type": "string"}}}
    text = vlm.generate("what is it?", [IMAGE], max_new_tokens=32, json_schema=schema)
    assert json.loads(text)["label"] == "mango"
    path, headers, body = server.requests[0]
    assert path == "/v1/chat/completions" and headers["Authorization"] == "Bearer k"
    assert body["model"] == "qwen3-vl" and body["max_tokens"] == 32
    assert body["response_format"]["json_schema"]["schema"] == schema
    image_part, text_part = body["messages"][0]["content"]
    assert text_part == {"type": "text", "text": "what is it?"}
    url = image_part["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    decoded = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))))
    assert np.array_equal(decoded, IMAGE)  # lossless round trip


def test_500_is_retried_with_backoff_then_succeeds(server):
    server.script = [(500, "overloaded", 0), (503, "still", 0), (200, "ok", 0)]
    vlm = OpenAIVLM(base_url=server.url, max_retries=2, backoff_s=0.05)
    t0 = time.perf_counter()
    assert vlm.generate("hi") == "ok"
    assert time.perf_counter() - t0 >= 0.05 + 0.1  # backoff 0.05 then 0.1
    assert len(server.requests) == 3


def test_500_exhausts_retries_with_a_clear_error(server):
    server.script = [(500, "boom", 0)] * 2
    vlm = OpenAIVLM(base_url=server.url, max_retries=1, backoff_s=0.0)
    with pytest.raises(VLMError, match=r"HTTP 500.*boom.*2 attempts"):
        vlm.generate("hi")


def test_client_error_is_not_retried(server):
    server.script = [(400, "bad schema", 0)]
    with pytest.raises(VLMError, match="HTTP 400"):
        OpenAIVLM(base_url=server.url, max_retries=3, backoff_s=0.0).generate("hi")
    assert len(server.requests) == 1


def test_timeout_raises_vlm_timeout(server):
    server.script = [(200, "late", 1.0), (200, "late", 1.0)]
    vlm = OpenAIVLM(base_url=server.url, timeout_s=0.2, max_retries=1, backoff_s=0.0)
    with pytest.raises(VLMTimeout, match=r"did not answer within 0\.2 s"):
        vlm.generate("hi")
    assert len(server.requests) == 2


def test_unreachable_server_names_the_url():
    port_server = ThreadingHTTPServer(("127.0.0.1", 0), BaseHTTPRequestHandler)
    port = port_server.server_address[1]
    port_server.server_close()  # nothing listens on this port now
    vlm = OpenAIVLM(base_url=f"http://127.0.0.1:{port}/v1", max_retries=1, backoff_s=0.0)
    with pytest.raises(VLMUnavailable, match=rf"127.0.0.1:{port}/v1/chat/completions.*running"):
        vlm.generate("hi")


def test_qwen_grounder_through_the_server(server):
    server.script = [
        (200, 'Here: ```json\n[{"bbox_2d": [250, 250, 500, 500]}]\n```', 0),
        (200, "[]", 0),
        (200, "I cannot see it", 0),
    ]
    vlm = OpenAIVLM(base_url=server.url, backoff_s=0.0)
    g = QwenGrounder(vlm, QwenGrounderConfig.for_task(TaskFamily.SORTING))
    c = Commitment("pick up the apple", "apple", Role.OBJECT, 0)
    found = g.ground(IMAGE, View.GLOBAL, c)
    assert found.box.as_xyxy() == (10, 5, 20, 10) and found.confidence == 1.0
    body = server.requests[0][2]
    assert "'apple'" in body["messages"][0]["content"][1]["text"]
    assert body["max_tokens"] == 16  # the paper's sorting budget
    assert g.ground(IMAGE, View.GLOBAL, c) is None
    with pytest.raises(GroundingError, match="unreadable"):
        g.ground(IMAGE, View.GLOBAL, c)


def test_vlm_planner_builds_plans_from_schema_answers(server):
    server.script = [
        (200, '{"fruit": "blue basket", "vegetable": "red basket"}', 0),
        (200, '```json\n{"objects": [{"label": "kiwi", "category": "fruit"},'
              ' {"label": "leek", "category": "vegetable"}]}\n```', 0),
        (200, "dog", 0),
        (200, '{"label": "x"}', 0),
    ]  # fmt: skip
    vlm = OpenAIVLM(base_url=server.url, backoff_s=0.0)
    images = {View.GLOBAL: IMAGE}
    plan = VLMPlanner(vlm, VLMPlannerConfig(TaskFamily.SORTING)).plan("sort them", images)
    assert [(s.obj, s.goal) for s in plan.subtasks] == [
        ("kiwi", "blue basket"),
        ("leek", "red basket"),
    ]
    rules_req, inventory_req = server.requests[0][2], server.requests[1][2]
    assert len(rules_req["messages"][0]["content"]) == 1  # text only
    assert inventory_req["messages"][0]["content"][0]["type"] == "image_url"
    assert inventory_req["response_format"]["json_schema"]["schema"] == SORTING_INVENTORY_SCHEMA
    spelled = VLMPlanner(vlm, VLMPlannerConfig(TaskFamily.SPELLING)).plan("spell it", images)
    assert spelled.facts["word"] == "dog"
    with pytest.raises(PlanError, match=r"VLM planner \(peg\) failed"):
        VLMPlanner(vlm, VLMPlannerConfig(TaskFamily.PEG)).plan("pegs", images)


def test_perception_holds_when_the_vlm_grounder_times_out(server):
    from hint.semantics.manager import StaticPlanner
    from hint.semantics.perception import Perception
    from hint.semantics.plan import pick_place_plan
    from hint.semantics.tracker import OracleTracker

    class Scene:
        def target_mask(self, view, entity):
            m = np.zeros(IMAGE.shape[:2], bool)
            m[5:10, 10:20] = True
            return m

    server.script = [(200, "late", 1.0), (200, '[{"bbox_2d": [250, 250, 500, 500]}]', 0)]
    vlm = OpenAIVLM(base_url=server.url, timeout_s=0.2, max_retries=0)
    plan = pick_place_plan("cup to tray", {"steps": [{"object": "cup", "goal": "tray"}]})
    p = Perception(StaticPlanner(plan), QwenGrounder(vlm), OracleTracker(Scene()))
    p.on_reset("cup to tray", {View.GLOBAL: IMAGE})
    images = {v: IMAGE for v in View}
    assert p.on_transition(1, images)[View.GLOBAL].source is TargetSource.HELD
    assert p.failures["vlm_timeout"] == 1 and p.commitment.target == "cup"  # counted apart
    state = p.on_frame(images)[View.GLOBAL]  # retried on the next frame
    assert state.source is TargetSource.GROUNDED and state.box.as_xyxy() == (10, 5, 20, 10)
    assert p.privileged  # the oracle tracker reads ground truth
