"""The bus shell: the DBC contract, E2E supervision, bus selection, the embedded bus, traces."""
