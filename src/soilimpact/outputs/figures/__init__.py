"""The study's figures, one module per family; every figure function writes png and pdf
(atomically) and returns its Figure (for the layout check, soilimpact.outputs.layout).

* ``render``: what they share (a bare Figure on the Agg canvas, ``save_figure``, text helpers);
* ``fig2_theory``: Fig. 2, the closed forms in both readings of the units;
* ``fig4_shapes``: Fig. 4, the deformed column (and the column drawing of the animation);
* ``fig5_fig6``: Figs. 5 and 6, eps1 and d0/d against v0, theory against the DEM;
* ``speed_penetration``: the impactor's speed against its penetration, and its fit table;
* ``calibration``: the virtual compression tests and their Duncan-Chang fits;
* ``inverse``: the inverse sweep.
"""
