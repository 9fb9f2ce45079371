"""The benchmark sections of `make bench`: one module each, a `run(...)` that measures and
returns a JSON-able dict (its figures and its `targets`); benchmarks/render.py formats them."""
