"""System identification: fit the cylinder model to rig data (``ehservo identify``).

``fit(data, experiment, free)`` returns a ``FitResult``; ``read_dataset`` reads
the CSV data contract; ``validate`` reports the fit on other data;
``ehservo.identify.excite`` designs excitation signals. See docs/identify.md.
"""

from ehservo.identify.data import Dataset, DataError, dataset_from_result, read_dataset
from ehservo.identify.experiment import Experiment, fit_percent
from ehservo.identify.output_error import fit
from ehservo.identify.parameters import parse_bounds
from ehservo.identify.uncertainty import FitResult

__all__ = ["Dataset", "DataError", "Experiment", "FitResult", "dataset_from_result", "fit",
           "fit_percent", "parse_bounds", "read_dataset"]
