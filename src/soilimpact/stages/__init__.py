"""The study's stages, one module (or package) per stage of the workflow.

``config`` (load, validate, convert the configuration), ``packing`` (protocol steps 1-3),
``impact`` (step 4: impactor, run, metrics, files, job), ``calibration`` (the virtual
compression tests), ``variants`` (replicates, sensitivity overlays, the inverse sweep),
``checkpoint`` (the one checkpointer of every stage) and the job helpers ``atomic``
(atomic file output), ``provenance`` and ``rulelog``. A stage may use the engine
(soilimpact.dem) and the analysis (soilimpact.analysis), never the outputs: see
docs/architecture.md.
"""
