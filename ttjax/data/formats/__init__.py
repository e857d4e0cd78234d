"""Readers and writers of trial files, one module per format: :mod:`~ttjax.data.formats.csv` (``.csv``),
:mod:`~ttjax.data.formats.npz` (``.npz``), :mod:`~ttjax.data.formats.mat` (MATLAB ``.mat``, v5 and v7.3) and
:mod:`~ttjax.data.formats.hdf5` (``.h5``/``.hdf5``); each module's docstring gives its layout.

Positions are ball centres, time in seconds; trial ids are strings. Each format has ``read(path)`` → a list of
:class:`ttjax.data.trials.RawTrial` (``row`` in errors as the module says) and ``write(path, trials)`` for a
list of :class:`ttjax.data.trials.Trial`; :mod:`ttjax.data.files` picks one by the file's extension.
"""
