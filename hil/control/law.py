"""The acceleration-based control law, eqs. (2)-(6), as a force reference::

    f_ref = w_p J_n (K_pos e + K_vel e') + w_f K_for (f_cmd - f_fb) + f_dis

w_p, w_f = 1, 0 is position control (eq. 2 times J_n), 0, 1 force control (eq. 3),
1/2, 1/2 the position/force control of eqs. (4)-(5), which MRS (eq. 6) and the
proposed method drive with recorded or blended commands.
"""

from numba import njit


@njit(cache=True)
def force_reference_nm(w_pos, w_for, jn, k_pos, k_vel, k_for, e_rad, e_dot_rad_s, f_cmd_nm, f_fb_nm, f_dis_nm):
    return (
        w_pos * jn * (k_pos * e_rad + k_vel * e_dot_rad_s)
        + w_for * k_for * (f_cmd_nm - f_fb_nm)
        + f_dis_nm
    )
