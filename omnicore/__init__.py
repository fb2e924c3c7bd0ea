"""The ground floor of the suite: what every package shares, on the standard library, numpy and PyYAML only.

- `omnicore.errors`: `UserError`, the root of every error a user's input can cause;
- `omnicore.typed`: the one typed-config mechanism (frozen dataclasses from YAML) and its one YAML loader;
- `omnicore.files`: atomic writes, path confinement, SHA-256 of files and canonical JSON;
- `omnicore.cli`: `run_main`, how every command maps errors and interrupts to exit statuses;
- `omnicore.interrupt`: a stop request that survives libraries which swallow KeyboardInterrupt.

It imports no other package of the suite (docs/architecture.md; `make lint` checks it).
"""
