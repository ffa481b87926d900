"""The bus shells around the pure core: the plant process, the HCU process, and `run` (both)."""
