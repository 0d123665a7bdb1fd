"""Products of a fitted camera for other systems: range/bearing heatmaps, a bearing formula, writers."""

from seaeye_calib.products.bearing_model import BearingModel as BearingModel
from seaeye_calib.products.bearing_model import fit_bearing_model as fit_bearing_model
from seaeye_calib.products.heatmap import Products as Products
from seaeye_calib.products.heatmap import compute_products as compute_products
from seaeye_calib.products.heatmap import range_bearing_sigma as range_bearing_sigma
