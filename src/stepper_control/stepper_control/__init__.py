"""The control blocks of the paper: speed filter, reference, controllers, laws."""
