# VLN-CE-style recurrent reference (the paper's Seq2Seq / CMA rows): a GRU over each frame's encoder
# embedding (RGB) and a depth grid, attending over a bidirectional-GRU instruction encoding; one
# action per step. It ignores the memory strategy (the recurrence is its memory) and trains on whole
# demo episodes. RGB-only: depth_source=estimate (the encoder's depth from RGB) or depth_grid=0.
name: seq2seq
frame_dim: ${oc.select:encoder.embed_dim,512}   # the encoder's embedding size (hf CLIP base: 512)
depth_grid: 4            # a 4x4 grid of log mean depth per frame (0: none)
depth_source: sensor     # sensor (the depth camera, RGB-D) | estimate (the encoder's depth from RGB: RGB-only)
hidden: 256
word_dim: 64
text_hidden: 128
dropout: 0.1
max_instruction_tokens: 80
tokenizer_vocab_size: 1000
seed: ${train_seed}
device: auto             # auto (cuda if available) | cpu | cuda | cuda:N
