"""Sweeps: many simulations as a few vmapped, sharded programs (padding, bucketing, batching)."""

from jaxpd.sweeps.sweep import MemberResult as MemberResult
from jaxpd.sweeps.sweep import SweepResult as SweepResult
from jaxpd.sweeps.sweep import format_table as format_table
from jaxpd.sweeps.sweep import plan_buckets as plan_buckets
from jaxpd.sweeps.sweep import sweep as sweep
