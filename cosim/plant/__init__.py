"""The plant: the FMU wrapper, the contract, inspection, the build of the built-in FMUs, the
identification of a third-party plant's onboard model."""
