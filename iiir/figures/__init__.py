"""The paper's figures and the studies' plots, one module per notebook (or system).

Every function takes the data it draws, returns the figure, and leaves saving
to :func:`iiir.figures.style.savefig`, so a notebook cell is a call and a save.
:mod:`~iiir.figures.style` holds the shared style and the one save helper;
:mod:`~iiir.figures.views` the interactive 3D views (Plotly) for JupyterLab.
"""
