"""Shot control: the MPC of thesis 5.2 (trajectory prediction engine + SAC / A-SAC)."""
