"""The AEPM paper's published figures (mean RMSE in degrees), to print beside ours."""

# Human3.6M S5, mean RMSE per action (Table "Results in Human3.6M").
H36M_S5_MEAN_RMSE_DEG = {
    "directions": 3.19, "discussion": 5.44, "eating": 2.71, "greeting": 4.81, "phoning": 10.81,
    "posing": 8.19, "purchases": 4.94, "sitting": 10.24, "sittingdown": 15.15, "smoking": 5.53,
    "takingphoto": 10.71, "waiting": 5.53, "walking": 3.45, "walkingdog": 6.08, "walkingtogether": 3.66,
}  # fmt: skip
H36M_S5_OVERALL_DEG = 6.70
H36M_S5_OVERALL_JOURNAL_DEG = 6.83
H36M_S5_WALKING_JOURNAL_DEG = 2.93
H36M_S5_BEST_OF_10_DEG = 2.69
# Joint-quantity table: number of input joints -> mean RMSE.
JOINT_QUANTITY_MEAN_RMSE_DEG = {3: 20.28, 4: 11.26, 8: 6.83, 15: 6.70}
CMU_MEAN_RMSE_DEG = {
    "walk and run": 7.40,
    "uneven terrain (subject 3)": 14.71,
    "basketball (subject 6)": 6.44,
}
