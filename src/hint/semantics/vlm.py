"""Vision-language model clients behind one small protocol.

``VLM.generate(prompt, images, max_new_tokens, json_schema)`` -> the model's text.
Backends: ``TransformersVLM`` (Qwen3-VL in-process through transformers) and
``OpenAIVLM`` (any OpenAI-compatible ``/v1/chat/completions`` server such as
vLLM or SGLang). Failures surface as ``VLMError`` subclasses only.
"""

from __future__ import annotations

import base64
import io
import json
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


class VLMError(RuntimeError):
    """A VLM call failed; callers keep their last result and retry later."""


class VLMUnavailable(VLMError):
    """The model cannot be loaded or the server cannot be reached."""


class VLMTimeout(VLMError):
    """The server did not answer within the timeout (after all retries)."""


class VLM(Protocol):
    def generate(
        self,
        prompt: str,
        images: Sequence[np.ndarray] = (),
        max_new_tokens: int = 128,
        json_schema: Mapping[str, Any] | None = None,
    ) -> str: ...


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"VLM images must be uint8 HxWx3 RGB, got {image.dtype} {image.shape}")
    return image


def image_data_url(image: np.ndarray) -> str:
    """uint8 HxWx3 -> ``data:image/png;base64,...`` (lossless, as servers accept it)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(_check_image(image)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


# ---------------------------------------------------------------- OpenAI-compatible server


@dataclass(frozen=True)
class OpenAIVLMConfig:
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "Qwen/Qwen3-VL-8B-Instruct"
    api_key: str | None = None  # sent as a bearer token when set
    timeout_s: float = 30.0  # per attempt
    max_retries: int = 2  # extra attempts after the first, on timeouts/5xx/connection errors
    backoff_s: float = 0.5  # wait before retry i is backoff_s * 2**i
    temperature: float = 0.0


class OpenAIVLM:
    """Chat completions with base64 images and optional JSON-schema constrained output."""

    def __init__(self, config: OpenAIVLMConfig | None = None, **overrides: Any) -> None:
        base = config or OpenAIVLMConfig()
        self.config = OpenAIVLMConfig(**{**base.__dict__, **overrides})

    @property
    def url(self) -> str:
        return self.config.base_url.rstrip("/") + "/chat/completions"

    def request_body(
        self,
        prompt: str,
        images: Sequence[np.ndarray],
        max_new_tokens: int,
        json_schema: Mapping[str, Any] | None,
    ) -> dict[str, Any]:
        content: list[dict[str, Any]] = [
            {"type": "image_url", "image_url": {"url": image_data_url(im)}} for im in images
        ]
        content.append({"type": "text", "text": prompt})
        body: dict[str, Any] = {
            "model": self.config.model,
            "messages": [{"role": "user", "content": content}],
            "max_tokens": int(max_new_tokens),
            "temperature": self.config.temperature,
        }
        if json_schema is not None:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "hint_output", "schema": dict(json_schema), "strict": True},
            }
        return body

    def generate(
        self,
        prompt: str,
        images: Sequence[np.ndarray] = (),
        max_new_tokens: int = 128,
        json_schema: Mapping[str, Any] | None = None,
    ) -> str:
        data = json.dumps(self.request_body(prompt, images, max_new_tokens, json_schema)).encode()
        headers = {"Content-Type": "application/json"}
        if self.config.api_key:
            headers["Authorization"] = f"Bearer {self.config.api_key}"
        attempts = self.config.max_retries + 1
        last: VLMError | None = None
        for attempt in range(attempts):
            if attempt:
                time.sleep(self.config.backoff_s * 2 ** (attempt - 1))
            try:
                return self._post(data, headers)
            except _Retryable as e:
                last = e.error
        assert last is not None
        raise type(last)(f"{last} (gave up after {attempts} attempts)")

    def _post(self, data: bytes, headers: dict[str, str]) -> str:
        req = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
        try:
            with urllib.request.urlopen(req, timeout=self.config.timeout_s) as resp:
                payload = json.loads(resp.read())
        except urllib.error.HTTPError as e:
            detail = e.read()[:300].decode(errors="replace")
            err = VLMError(f"{self.url} answered HTTP {e.code}: {detail}")
            if e.code >= 500 or e.code == 429:
                raise _Retryable(err) from None
            raise err from None
        except TimeoutError as e:
            raise _Retryable(
                VLMTimeout(f"{self.url} did not answer within {self.config.timeout_s} s")
            ) from e
        except urllib.error.URLError as e:
            if isinstance(e.reason, TimeoutError | socket.timeout):
                raise _Retryable(
                    VLMTimeout(f"{self.url} did not answer within {self.config.timeout_s} s")
                ) from e
            raise _Retryable(
                VLMUnavailable(
                    f"cannot reach the VLM server at {self.url} ({e.reason}); check that the "
                    "server (vLLM/SGLang) is running and that base_url and port are right"
                )
            ) from e
        except (ValueError, ConnectionError) as e:
            raise _Retryable(VLMError(f"{self.url} sent an unreadable response: {e}")) from e
        try:
            text = payload["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise VLMError(f"{self.url} response has no choices[0].message.content") from None
        if not isinstance(text, str):
            raise VLMError(f"{self.url} returned non-text content: {text!r}"[:200])
        return text


class _Retryable(Exception):
    def __init__(self, error: VLMError) -> None:
        super().__init__(str(error))
        self.error = error


# ---------------------------------------------------------------- in-process (transformers)

QWEN3_VL_HUB_ID = "Qwen/Qwen3-VL-8B-Instruct"  # the paper's Task Manager / grounder


@dataclass(frozen=True)
class TransformersVLMConfig:
    device: str = "cpu"
    dtype: str = "auto"  # torch dtype name for from_pretrained ("bfloat16" on GPUs)


class TransformersVLM:
    """Qwen3-VL through transformers: chat template, images, greedy generation.

    ``json_schema`` cannot constrain in-process decoding here; the schema is
    appended to the prompt as an instruction and callers validate the reply
    (``hint.semantics.parse.parse_json``).
    """

    def __init__(self, model: Any, processor: Any, config: TransformersVLMConfig | None = None):
        self.config = config or TransformersVLMConfig()
        self.model = model.eval().to(self.config.device)
        self.processor = processor

    @classmethod
    def from_pretrained(
        cls, path_or_id: str = QWEN3_VL_HUB_ID, config: TransformersVLMConfig | None = None
    ) -> TransformersVLM:
        from transformers import AutoProcessor, Qwen3VLForConditionalGeneration

        config = config or TransformersVLMConfig()
        try:
            processor = AutoProcessor.from_pretrained(path_or_id)
            model = Qwen3VLForConditionalGeneration.from_pretrained(path_or_id, dtype=config.dtype)
        except (OSError, ValueError) as e:
            raise VLMUnavailable(
                f"TransformersVLM: cannot load Qwen3-VL from {path_or_id!r} "
                f"({type(e).__name__}: {e}). Download {QWEN3_VL_HUB_ID} (e.g. `hf download "
                f"{QWEN3_VL_HUB_ID} --local-dir DIR`) and pass DIR, or serve it with vLLM/SGLang "
                "and use OpenAIVLM (no network here)."
            ) from e
        return cls(model, processor, config)

    def messages(self, prompt: str, n_images: int, json_schema) -> list[dict[str, Any]]:
        if json_schema is not None:
            prompt += "\nAnswer with JSON matching this schema: " + json.dumps(json_schema)
        content: list[dict[str, Any]] = [{"type": "image"} for _ in range(n_images)]
        content.append({"type": "text", "text": prompt})
        return [{"role": "user", "content": content}]

    def generate(
        self,
        prompt: str,
        images: Sequence[np.ndarray] = (),
        max_new_tokens: int = 128,
        json_schema: Mapping[str, Any] | None = None,
    ) -> str:
        import torch

        images = [_check_image(im) for im in images]
        text = self.processor.apply_chat_template(
            self.messages(prompt, len(images), json_schema),
            tokenize=False,
            add_generation_prompt=True,
        )
        inputs = self.processor(text=[text], images=images or None, return_tensors="pt")
        inputs = inputs.to(self.config.device)
        try:
            with torch.inference_mode():
                out = self.model.generate(**inputs, max_new_tokens=max_new_tokens, do_sample=False)
        except RuntimeError as e:
            raise VLMError(f"Qwen3-VL generation failed: {e}") from e
        new = out[:, inputs["input_ids"].shape[1] :]
        return self.processor.batch_decode(new, skip_special_tokens=True)[0]
