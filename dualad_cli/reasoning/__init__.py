"""The DualAD upper layer: scene encoder, prompts, language models, cache, speed advisor."""
