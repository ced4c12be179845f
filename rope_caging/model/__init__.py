"""The data model every layer shares: errors, parameters (one table), result types, tolerances."""
