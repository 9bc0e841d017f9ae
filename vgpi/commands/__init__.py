"""The CLI glue of each stage: load the inputs, run the stage, write its results (one module a verb)."""
