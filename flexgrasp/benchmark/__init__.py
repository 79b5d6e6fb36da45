"""The scene benchmark: receptacles, physics placement, the ReplicaGrasp format."""
