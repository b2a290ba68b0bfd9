"""Deployment: the actor exported as single-precision C (`actor_export`) and the target-ISA checks of
the flight code on a Cortex-M4F under QEMU (`qemu`, run by `make firmware-check`)."""
