"""Tokenizers trained here (no hub downloads): byte-level BPE as a ``PreTrainedTokenizerFast``."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from tokenizers import AddedToken, Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers
from transformers import PreTrainedTokenizerFast

PAD, UNK, BOS, EOS = "<pad>", "<unk>", "<s>", "</s>"


def train_tokenizer(
    texts: Iterable[str],
    vocab_size: int = 2000,
    special_tokens: Sequence[str] = (),
    lowercase: bool = False,
    added_tokens: Sequence[str] = (),
) -> PreTrainedTokenizerFast:
    """Train a byte-level BPE tokenizer on ``texts``; ``special_tokens`` become single tokens, and so
    do ``added_tokens`` (plain text, decoded as written: e.g. action symbols, one token each)."""
    specials = [PAD, UNK, BOS, EOS, *[t for t in special_tokens if t not in (PAD, UNK, BOS, EOS)]]
    tok = Tokenizer(models.BPE(unk_token=UNK))
    if lowercase:
        tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=specials,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(texts, trainer=trainer)
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token=PAD,
        unk_token=UNK,
        bos_token=BOS,
        eos_token=EOS,
        additional_special_tokens=list(specials[4:]),
    )
    if added_tokens:
        fast.add_tokens([AddedToken(t, normalized=False) for t in added_tokens])
    return fast
