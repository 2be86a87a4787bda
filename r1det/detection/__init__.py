"""Detection: the off-line stage (frozen backbone, RPN, RoI feature head) and the on-line stage
(FALKON classifiers, Minibootstrap, RLS box refiner) of the r1det detector."""
