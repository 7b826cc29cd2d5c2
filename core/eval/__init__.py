"""Evaluation: the contrastive evaluator (``network``) and its training (``training``,
``accuracy``), the clips evaluated (``samples``), the metrics (``metrics``), and the two reports,
``paper`` (the paper's metrics, docs/RESULTS.md) and ``control`` (path following, docs/CONTROL.md),
over one ``runner``, one ``command`` line and typed ``results``. The commands are in core.tools;
nothing here ships in the add-on."""
