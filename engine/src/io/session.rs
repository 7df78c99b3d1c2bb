//! Session files (`*.sagitta.json`).
