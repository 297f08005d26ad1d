"""The analysis: the theory, the measures and the judgement of the paper's claims.

``theory`` (the closed forms, Eq. 12 and 17, in both readings of the units), ``measure``
(the measures of docs/study.md §4 on plain arrays), ``fits`` (the Duncan-Chang fit of a
compression curve), ``results`` (the readers of the impact stage's files) and ``claims``
(each claim of the paper checked by an explicit rule). Pure functions on numbers, arrays
and the stages' files; imports only the engine's energy bookkeeping (soilimpact.dem) and
itself: see docs/architecture.md.
"""
