"""The navigation prompt of the paper ("Navigation Instructions") as token ids, and the answer trie.

Chat layout (Qwen2 role markers; ``<image>`` repeated once per visual token)::

    <|im_start|>system
    You are a robot designed for navigation tasks.<|im_end|>
    <|im_start|>user
    Instruction: {instruction}
    Action space: {Move Forward 25cm, Turn Left 15 degrees, Turn Right 15 degrees, Stop}
    Predict the next 4 actions.
    Previous actions: {the last `history` executed actions}      (only when history > 0)
    Historical memory:
    <image>...<image>
    ...
    Current observation:
    <image>...<image>
    ...<|im_end|>
    <|im_start|>assistant
    Move Forward 25cm, Move Forward 25cm, Turn Left 15 degrees, Stop<|im_end|>

In the ``symbols`` vocabulary the actions are written without separators (``↑↑←STOP``) and each
symbol is one added token of a tokenizer trained here (``action_tokens``): one token per action,
the same in the answer and in the history.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Sequence

from decovln.core.actions import CHUNK_SIZE, SEPARATORS, VOCABULARIES, Action

IMAGE_TOKEN, IM_START, IM_END = "<image>", "<|im_start|>", "<|im_end|>"
SPECIAL_TOKENS = (IMAGE_TOKEN, IM_START, IM_END)
SYSTEM_MESSAGE = "You are a robot designed for navigation tasks."
ACTION_ORDER = (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP)


def valid_chunks(chunk_size: int = CHUNK_SIZE) -> list[tuple[Action, ...]]:
    """Every chunk the policy may emit: ``chunk_size`` moves, or fewer moves followed by STOP."""
    moves = ACTION_ORDER[:3]
    full = list(itertools.product(moves, repeat=chunk_size))
    stopped = [(*m, Action.STOP) for k in range(chunk_size) for m in itertools.product(moves, repeat=k)]
    return full + stopped


ANSWER_SEPARATORS = {"words": ", ", "symbols": ""}


def answer_text(actions: Sequence[Action], vocabulary: str) -> str:
    """Actions as the policy reads and writes them (``symbols``: no separators)."""
    words = VOCABULARIES[vocabulary]
    return ANSWER_SEPARATORS[vocabulary].join(words[Action(int(a))] for a in actions)


def action_tokens(vocabulary: str) -> list[str]:
    """Texts a tokenizer trained here keeps as single tokens (``symbols``: the four symbols)."""
    return [VOCABULARIES[vocabulary][a] for a in ACTION_ORDER] if vocabulary == "symbols" else []


INSTRUCTION_POSITIONS = ("before", "after")
MEMO_TEXTS = 1 << 16  # texts whose token ids a prompt keeps (a train set's instructions and every answer)


def prompt_pieces(vocabulary: str, instruction_position: str = "before") -> dict[str, str]:
    """The fixed texts of the prompt around the instruction and the frames (``instruction_position``:
    the instruction before the visual context, as the paper, or after it, last before the answer)."""
    if instruction_position not in INSTRUCTION_POSITIONS:
        raise ValueError(f"policy 'vlm': instruction_position={instruction_position!r}; valid: {', '.join(INSTRUCTION_POSITIONS)}")
    if vocabulary not in VOCABULARIES:
        raise ValueError(f"policy 'vlm': vocabulary={vocabulary!r}; valid: {', '.join(VOCABULARIES)}")
    words = VOCABULARIES[vocabulary]
    space = SEPARATORS[vocabulary].join(words[a] for a in ACTION_ORDER)
    user = f"{IM_START}system\n{SYSTEM_MESSAGE}{IM_END}\n{IM_START}user\n"
    task = f"Action space: {{{space}}}\nPredict the next {CHUNK_SIZE} actions.\n"
    after = instruction_position == "after"
    pieces = {
        "head": user if after else f"{user}Instruction: ",
        "task": task if after else f"\n{task}",
        "history": "Previous actions: ",
        "memory": "Historical memory:\n",
        "current": "Current observation:\n",
        "newline": "\n",
    }
    if after:
        pieces["instruction"] = "Instruction: "
    pieces["tail"] = f"{IM_END}\n{IM_START}assistant\n"
    return pieces


def template_texts(vocabulary: str, instruction_position: str = "before") -> list[str]:
    """Every fixed prompt piece and every valid answer: the tokenizer corpus besides instructions."""
    return [*prompt_pieces(vocabulary, instruction_position).values(), *(answer_text(c, vocabulary) for c in valid_chunks())]


class NavigationPrompt:
    """Builds prompt and answer token ids with a tokenizer that knows ``SPECIAL_TOKENS``.

    ``history``: how many of the last executed actions the prompt shows (0: no history line).
    ``max_instruction_tokens``: longer instructions are cut to their first that many tokens, with a
    warning that says how many were cut.
    """

    def __init__(self, tokenizer, vocabulary: str, history: int = 0, max_instruction_tokens: int = 512,
                 instruction_position: str = "before") -> None:
        if history < 0:
            raise ValueError(f"policy 'vlm': history={history} must be >= 0")
        if max_instruction_tokens < 1:
            raise ValueError(f"policy 'vlm': max_instruction_tokens={max_instruction_tokens} must be >= 1")
        self.max_instruction_tokens = int(max_instruction_tokens)
        missing = [t for t in SPECIAL_TOKENS if tokenizer.convert_tokens_to_ids(t) in (None, tokenizer.unk_token_id)]
        if missing:
            raise ValueError(f"policy 'vlm': the tokenizer lacks the special token(s) {', '.join(missing)}")
        self.tokenizer, self.vocabulary, self.history = tokenizer, vocabulary, int(history)
        self.image_id = tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
        self.end_id = tokenizer.convert_tokens_to_ids(IM_END)
        self.instruction_position = instruction_position
        self._memo: dict[str, tuple[int, ...]] = {}
        self._pieces = {k: self._ids(v) for k, v in prompt_pieces(vocabulary, instruction_position).items()}

    def _ids(self, text: str) -> list[int]:
        """``text``'s token ids (memoized: answers and instructions repeat across decisions and passes)."""
        ids = self._memo.get(text)
        if ids is None:
            ids = tuple(self.tokenizer(text, add_special_tokens=False)["input_ids"])
            if len(self._memo) < MEMO_TEXTS:
                self._memo[text] = ids
        return list(ids)

    def _instruction(self, text: str) -> list[int]:
        ids = self._ids(text.strip())
        if len(ids) > self.max_instruction_tokens:
            warnings.warn(f"policy 'vlm': an instruction of {len(ids)} tokens was cut to its first "
                          f"{self.max_instruction_tokens} (policy.max_instruction_tokens); {len(ids) - self.max_instruction_tokens} cut",
                          stacklevel=2)
            ids = ids[: self.max_instruction_tokens]
        return ids

    def prompt(self, instruction: str, memory_tokens: Sequence[int], recent_tokens: Sequence[int],
               history: Sequence[int] = ()) -> list[int]:
        """Prompt ids with ``n`` image placeholders per frame (memory frames, then recent frames);
        ``history``: the actions executed so far (the last ``self.history`` are shown)."""
        p = self._pieces
        after = self.instruction_position == "after"
        ids = p["head"] + ([] if after else self._instruction(instruction)) + p["task"]
        if self.history:
            shown = list(history)[-self.history:]
            ids += p["history"] + (self._ids(answer_text(shown, self.vocabulary)) if shown else []) + p["newline"]
        ids += p["memory"]
        for n in memory_tokens:
            ids += [self.image_id] * n + p["newline"]
        ids += p["current"]
        for n in recent_tokens:
            ids += [self.image_id] * n + p["newline"]
        if after:
            ids += p["instruction"] + self._instruction(instruction)
        return ids + p["tail"]

    def packed_prefix(self, instruction: str) -> list[int]:
        """The stream-packed sequence's prefix: system and user header, instruction, task text."""
        if self.instruction_position != "before":
            raise ValueError("policy 'vlm': packing puts the instruction first (frames attend to it); "
                             f"instruction_position={self.instruction_position!r} needs packing=false")
        return self._pieces["head"] + self._instruction(instruction) + self._pieces["task"]

    @property
    def packed_tail(self) -> list[int]:
        """The packed stream's answer branch opens with one ``<|im_start|>``: its output predicts
        the first answer token (one token per decision, where the chat tail would cost several)."""
        return [self.tokenizer.convert_tokens_to_ids(IM_START)]

    def action(self, action: int) -> list[int]:
        """One executed action's ids as the packed stream holds it."""
        return self._ids(answer_text([Action(int(action))], self.vocabulary))

    def instruction_span(self, instruction: str, prompt_length: int) -> tuple[int, int]:
        """Where the instruction's tokens sit in a ``prompt(instruction, ...)`` of ``prompt_length``
        ids: ``[start, end)``."""
        length = len(self._instruction(instruction))
        if self.instruction_position == "after":
            end = prompt_length - len(self._pieces["tail"])
            return end - length, end
        start = len(self._pieces["head"])
        return start, start + length

    def answer(self, actions: Sequence[Action]) -> list[int]:
        return self._ids(answer_text(actions, self.vocabulary)) + [self.end_id]

    def answer_weights(self, actions: Sequence[Action], weights: Sequence[float]) -> list[float]:
        """A loss weight per ``answer(actions)`` token: each action's weight on its own tokens (and
        the separator before it), the end token weighted 1."""
        ids = self.answer(actions)
        out, done = [], 0
        for k, w in enumerate(weights):
            prefix = self._ids(answer_text(actions[: k + 1], self.vocabulary))
            upto = len(prefix)
            if ids[done:upto] != prefix[done:]:
                raise ValueError(f"policy 'vlm': the answer tokens of {list(actions)} do not split per action")
            out += [float(w)] * (upto - done)
            done = upto
        return out + [1.0] * (len(ids) - done)

    def text_answer(self, text: str) -> list[int]:
        """A free-text answer (visual-language QA samples) as answer ids."""
        return self._ids(text.strip()) + [self.end_id]

    def decode(self, answer_ids: Sequence[int]) -> str:
        return self.tokenizer.decode([i for i in answer_ids if i != self.end_id], skip_special_tokens=False)


class AnswerTrie:
    """Token trie over the answers of every valid chunk; constrained greedy decoding walks it."""

    def __init__(self, prompt: NavigationPrompt) -> None:
        self.children: list[dict[int, int]] = [{}]
        for chunk in valid_chunks():
            node = 0
            for token in prompt.answer(chunk):
                if token not in self.children[node]:
                    self.children.append({})
                    self.children[node][token] = len(self.children) - 1
                node = self.children[node][token]
        self.depth = max(len(prompt.answer(c)) for c in valid_chunks())

    def allowed(self, node: int) -> list[int]:
        return list(self.children[node])

    def step(self, node: int, token: int) -> int:
        return self.children[node][token]

    def is_leaf(self, node: int) -> bool:
        return not self.children[node]

    def choose(self, node: int, logits) -> tuple[list[int], int]:
        """The greedy token at ``node`` (``logits`` over the vocabulary) and the tokens the trie then
        forces: ``(chain, the node after it)``."""
        allowed = self.allowed(node)
        chain = [allowed[int(logits[allowed].argmax())]]
        node = self.step(node, chain[0])
        while len(self.allowed(node)) == 1:
            chain.append(self.allowed(node)[0])
            node = self.step(node, chain[-1])
        return chain, node
