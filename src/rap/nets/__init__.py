"""Networks stacked over a population axis: MLPs, Gaussian policies, values, observation normalisers."""

from rap.nets.distributions import gaussian_entropy, gaussian_kl, gaussian_log_prob, gaussian_sample
from rap.nets.normalization import RunningMeanStd
from rap.nets.policies import PolicySample, PopulationGaussianPolicy, PopulationValue
from rap.nets.population_mlp import PopulationMLP

__all__ = [
    "PolicySample",
    "PopulationGaussianPolicy",
    "PopulationMLP",
    "PopulationValue",
    "RunningMeanStd",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_log_prob",
    "gaussian_sample",
]
