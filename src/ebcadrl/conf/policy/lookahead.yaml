# One-step lookahead over the 81 holonomic actions: the defaults of PolicyConfig
# (ebcadrl/policy/lookahead.py; kernels: docs/compilation.md).
