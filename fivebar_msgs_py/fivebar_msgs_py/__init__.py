"""The five-bar cell's interface contract: topic names, QoS, joint names, layouts, conversions."""
