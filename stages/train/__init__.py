"""The train stage (see :mod:`stages.train.stage`); data windows in :mod:`stages.train.data`."""
