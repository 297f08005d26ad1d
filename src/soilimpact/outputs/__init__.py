"""The outputs: figures, tables and the layout check, from the stages' files and the analysis.

``figures/`` (one module per figure family), ``tables`` (Table 1, the comparison and the
claims tables), ``sweeps`` (the tables of the variant runs), ``animation`` (an impact as a
GIF) and ``layout`` (the reviewer's check of a drawn figure). Nothing in the package
imports the outputs; the workflow scripts call them: see docs/architecture.md.
"""
