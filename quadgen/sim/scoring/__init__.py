"""What a flight is scored and drawn with: metrics of ||e_eta|| (RMSE, eq 26 bins), the paper's
figures, and the files a result folder holds.

Deliberately empty of imports: import the submodules you need.
"""
