/* The robot plant's step loop in C: the same arithmetic as MultibodyWheels._step_planar
 * (sim_wheel/stairs/multibody.py), which stays the reference and the fallback.
 *
 * Per step: mj_step1; every wheel circle against the stair features; eq. 17's normal force
 * and the Fig. 6 friction at the slip velocity of the wheel's surface point written to the
 * contact site actuators (velocity terms as the actuators' bias, integrated implicitly by
 * implicitfast); the optional joint stop; mj_transmission; mj_step2; mj_fwdVelocity; the
 * step redone from its start while a contact's friction is off the law at its end slip speed
 * (at most max_iter solves); the energy bookkeeping with trapezoidal velocities. Compiled at
 * first use against the installed MuJoCo's headers (stickslip_sim.stairs.fast).
 *
 * What it leaves out of MuJoCo's pipeline, each the same step bit for bit (the test against
 * the Python loop checks it): mj_step1's and the idle contact slots' site Jacobians
 * (cheap_trn, use_site), MuJoCo's collision (and its constraints) when no geom pair can touch
 * (may_touch), the energy but in a call's last step, and of the mj_fwdVelocity after
 * mj_step2 what the step does not read (end_velocity, checked once per context).
 *
 * three_d (Robot3DPlant, stairs/robot3d.py, whose _step_python is the reference there): the
 * wheels of side 1 meet the second features with the second friction law, the contact-point
 * velocities take the lateral lever arms (roll and yaw rates times the wheel's y), a second
 * stop, and the wheels' yaw moment. With three_d = 0 the planar arithmetic is unchanged.
 */
#include <math.h>
#include <string.h>
#include <mujoco/mujoco.h>

#define SLOTS 2
#define MAXW 8
#define MAXF 64
#define MAXP 256

/* The stairs as features (one side's, in 3-D), and a friction law (Fig. 6). */
typedef struct {
  int ntread, nriser, nnose;
  double tread[MAXF][3], riser[MAXF][3], nose[MAXF][2];
} Feat;

typedef struct { double mu_s, mu_k, v_s, v_k; } Law;

typedef struct {
  /* wheels */
  int nw;
  int body[MAXW], dof[MAXW], motor[MAXW];
  int site[MAXW][SLOTS], tact[MAXW][SLOTS], nact[MAXW][SLOTS];
  int root;
  double r;
  /* stairs features (3-D: the left side's) */
  Feat feat;
  /* laws (3-D: the left side's friction) */
  Law law;
  double k_c, n_exp, c_max, d_max;
  /* stop on one joint (stop_act < 0: none) */
  int stop_act, stop_qadr, stop_dof;
  double stop_lo, stop_hi, stop_k, stop_c;
  double stop_b[3];
  /* accumulators: motor, damping, tang, normal, constraint */
  double acc[5];
  /* per wheel: slip, slip_sliding, contact_work, work_in, motor_energy, main_v, main_n,
     n_sum, t_sum, in_contact, slip_min; then, of the last step, the axle (x, z) its contacts
     were found at and the energy stored in their penetrations (-1: not known) */
  double w[MAXW][14];
  /* actuators used last step (flags by actuator id) */
  int nused;
  int used[4 * MAXW * SLOTS];
  /* the step's friction iteration: at most max_iter solves per step; a step is redone,
     linearised at its end slip speeds, while any contact's friction is off the law at the
     end slip speed by more than tol * N */
  int max_iter;
  double tol;
  /* counters: steps redone at least once, steps left off the law after max_iter solves */
  double redo[2];
  /* 3-D (Robot3DPlant): wheels with side[wi] = 1 meet feat2 with law2; contact-point
     velocities with the lateral lever arms; a second stop; the wheels' yaw moment
     (last step, integral, peak |.|). three_d = 0: the planar arithmetic, untouched. */
  int three_d;
  int side[MAXW];
  Feat feat2;
  Law law2;
  int stop2_act, stop2_qadr, stop2_dof;
  double stop2_b[3];
  double yaw[3];
  /* the collision skip: the (moving geom, fixed geom) pairs MuJoCo's collision could test
     (npair < 0: never skip); pad [m] on the moving geoms' boxes; primed once a step ran */
  int npair;
  int pair[MAXP][2];
  double pad;
  int primed;
  /* the step's end velocities (end_velocity): 0 not yet checked, 1 by the parts of
     mj_fwdVelocity the step reads, -1 by mj_fwdVelocity (the parts differ from it here) */
  int vel_mode;
} Ctx;

static double mu_of(const Law* c, double v) {
  double a = v < 0.0 ? -v : v, m;
  if (a >= c->v_k) {
    m = c->mu_k;
  } else if (a > c->v_s) {
    double d = (a - c->v_s) / (c->v_k - c->v_s);
    m = c->mu_s + (c->mu_k - c->mu_s) * d * d * (3.0 - 2.0 * d);
  } else {
    double u = a / c->v_s;
    m = 0.5 * c->mu_s * u * (3.0 - u * u);
  }
  return v < 0.0 ? -m : m;
}

static double dmu_of(const Law* c, double v) {
  double a = v < 0.0 ? -v : v;
  if (a >= c->v_k) return 0.0;
  if (a > c->v_s) {
    double w = c->v_k - c->v_s, d = (a - c->v_s) / w;
    return (c->mu_k - c->mu_s) * 6.0 * d * (1.0 - d) / w;
  }
  double u = a / c->v_s;
  return 1.5 * c->mu_s * (1.0 - u * u) / c->v_s;
}

typedef struct { double g, nx, nz, px, pz; } Con;

static int contacts(const Feat* c, double r, double cx, double cz, Con* out, int cap) {
  double hi = cx + r;
  int n = 0;
  for (int i = 0; i < c->ntread && n < cap; i++) {
    double x0 = c->tread[i][0], x1 = c->tread[i][1], z = c->tread[i][2];
    if (x0 <= cx && cx <= x1 && z < cz && cz < z + r) {
      Con k = {r - (cz - z), 0.0, 1.0, cx, z};
      out[n++] = k;
    }
  }
  for (int i = 0; i < c->nriser && n < cap; i++) {
    double xr = c->riser[i][0], z0 = c->riser[i][1], z1 = c->riser[i][2];
    if (cx < xr && xr < hi && z0 <= cz && cz <= z1) {
      Con k = {r - (xr - cx), -1.0, 0.0, xr, cz};
      out[n++] = k;
    }
  }
  for (int i = 0; i < c->nnose && n < cap; i++) {
    double xn = c->nose[i][0], zn = c->nose[i][1];
    if (cx < xn && xn < hi && cz > zn) {
      double dx = cx - xn, dz = cz - zn, d2 = dx * dx + dz * dz;
      if (d2 < r * r) {
        double d = sqrt(d2);
        Con k = {r - d, dx / d, dz / d, xn, zn};
        out[n++] = k;
      }
    }
  }
  return n;
}

typedef struct {
  int wi, ta, na;
  double tx, tz, nx, nz, ex, ez, vt, vn, n0, coeff;
  double vl, ft0, b2; /* linearised at slip speed vl: ft = ft0 + b2 (v - vl) */
  double vt1, vn1;
} Rec;

/* The tangential actuator linearised at slip speed vl: the friction -mu(vl) N plus, where
   the law's slope is positive (the stick region) and stiff is set, that slope as velocity
   bias (stiff 0: the friction -mu(vl) N alone, never above mu_s N). */
static void linearise(const mjModel* m, mjData* d, const Law* c, Rec* q, double vl,
                      int stiff) {
  double b2 = stiff ? dmu_of(c, vl) : 0.0;
  b2 = b2 > 0.0 ? -b2 * q->n0 : 0.0;
  const double ft0 = -mu_of(c, vl) * q->n0;
  q->vl = vl;
  q->ft0 = ft0;
  q->b2 = b2;
  m->actuator_biasprm[q->ta * mjNBIAS + 2] = b2;
  d->ctrl[q->ta] = ft0 - b2 * vl;
}

/* The slip and normal speeds at the contacts after the step; the largest |friction - law|
   relative to N. */
static const Law* law_of(const Ctx* c, int wi) {
  return (c->three_d && c->side[wi]) ? &c->law2 : &c->law;
}

static double end_speeds(const mjData* d, const Ctx* c, Rec* recs, int nrec, double ox,
                         double oy, double oz) {
  double worst = 0.0;
  for (int i = 0; i < nrec; i++) {
    Rec* q = recs + i;
    const int b = c->body[q->wi];
    const double cx = d->xpos[3 * b], cz = d->xpos[3 * b + 2];
    const double* cv = d->cvel + 6 * b;
    const double om = cv[1];
    double vpx, vpz;
    if (c->three_d) { /* as Robot3DPlant._step_python */
      const double cy = d->xpos[3 * b + 1], wx = cv[0], wz = cv[2];
      vpx = cv[3] + om * (cz - oz) - wz * (cy - oy) + om * q->ex;
      vpz = cv[5] + wx * (cy - oy) - om * (cx - ox) + om * q->ez;
    } else {
      vpx = cv[3] + om * (cz - oz) + om * q->ex;
      vpz = cv[5] - om * (cx - ox) + om * q->ez;
    }
    q->vt1 = q->tx * vpx + q->tz * vpz;
    q->vn1 = q->nx * vpx + q->nz * vpz;
    if (q->n0 > 0.0) {
      const double ft = q->ft0 + q->b2 * (q->vt1 - q->vl);
      double e = ft + mu_of(law_of(c, q->wi), q->vt1) * q->n0;
      e = (e < 0.0 ? -e : e) / q->n0;
      if (e > worst) worst = e;
    }
  }
  return worst;
}

/* A joint stop's penalty (K, C beyond [lo, hi]) as its actuator's affine bias; returns q. */
static double set_stop(const mjModel* m, mjData* d, const Ctx* c, int act, int qadr,
                       double* sb) {
  const double q = d->qpos[qadr];
  double b0 = 0.0, b1 = 0.0, bb = 0.0;
  if (q > c->stop_hi) { b0 = c->stop_k * c->stop_hi; b1 = -c->stop_k; bb = -c->stop_c; }
  else if (q < c->stop_lo) { b0 = c->stop_k * c->stop_lo; b1 = -c->stop_k; bb = -c->stop_c; }
  if (b0 != sb[0] || b1 != sb[1] || bb != sb[2]) {
    sb[0] = b0; sb[1] = b1; sb[2] = bb;
    m->actuator_biasprm[act * mjNBIAS] = b0;
    m->actuator_biasprm[act * mjNBIAS + 1] = b1;
    m->actuator_biasprm[act * mjNBIAS + 2] = bb;
  }
  return q;
}

/* The contact actuators' transmission: on (1), each a joint transmission on its wheel's hinge
 * (one scalar moment); off (0), back to its contact site. mj_step1's own mj_transmission would
 * compute their site Jacobians with the last step's gears, which the step then replaces before
 * its explicit mj_transmission (and the actuators' velocities, which mj_step1 derives from
 * those moments: the used ones are set from the contact, the others act with zero force and
 * zero bias); so every step runs mj_step1 with them all on their hinges, and puts back on
 * its site only each actuator of a contact found (use_site) before the step's own
 * mj_transmission. The others stay on their hinges through mj_step2: with zero force and
 * zero bias slope they add nothing to the forces or to the implicit derivative (MuJoCo skips
 * them), so the step is the same, without a wasted site Jacobian per idle contact actuator.
 * The model is as built between calls (cheap_trn(0) before returning). */
static void use_site(const mjModel* m, const Ctx* c, int wi, int k) {
  const int acts[2] = {c->tact[wi][k], c->nact[wi][k]};
  for (int a = 0; a < 2; a++) {
    m->actuator_trntype[acts[a]] = mjTRN_SITE;
    m->actuator_trnid[2 * acts[a]] = c->site[wi][k];
  }
}

static void cheap_trn(const mjModel* m, const Ctx* c, int on) {
  for (int wi = 0; wi < c->nw; wi++) {
    const int j = m->dof_jntid[c->dof[wi]];
    for (int k = 0; k < SLOTS; k++) {
      const int acts[2] = {c->tact[wi][k], c->nact[wi][k]};
      for (int a = 0; a < 2; a++) {
        m->actuator_trntype[acts[a]] = on ? mjTRN_JOINT : mjTRN_SITE;
        m->actuator_trnid[2 * acts[a]] = on ? j : c->site[wi][k];
      }
    }
  }
}

/* Could MuJoCo's collision find a contact this step? Each geom's oriented box (its geom_aabb
 * in its own frame, at its last computed pose) against the other's, grown by the margins and
 * pad, on the separating axes of the world and of the two boxes' faces: a gap on any one of
 * them means the boxes (and so the geoms inside them) are farther apart than that. When no
 * pair can touch, mj_step1 runs with contacts disabled: MuJoCo's collision would have found
 * none (ncon = 0 either way), so the step is the same, without the broad and narrow phases.
 * pad covers the motion in one step since those poses were computed. (Axes left out, the
 * edges' cross products, only make the test say "may touch" more often.) */
typedef struct { double c[3], ax[3][3], h[3], w[3]; } Obb; /* w: half extents in the world */

static void obb_of(const mjModel* m, const mjData* d, int g, Obb* o) {
  const double* p = d->geom_xpos + 3 * g;
  const double* R = d->geom_xmat + 9 * g;
  const double* bb = m->geom_aabb + 6 * g;
  for (int a = 0; a < 3; a++) {
    o->c[a] = p[a] + R[3 * a] * bb[0] + R[3 * a + 1] * bb[1] + R[3 * a + 2] * bb[2];
    o->w[a] = fabs(R[3 * a]) * bb[3] + fabs(R[3 * a + 1]) * bb[4] + fabs(R[3 * a + 2]) * bb[5];
    for (int k = 0; k < 3; k++) o->ax[k][a] = R[3 * a + k]; /* the box's axis k in the world */
    o->h[a] = bb[3 + a];
  }
}

/* The box's half extent along unit vector u. */
static double obb_reach(const Obb* o, const double* u) {
  double r = 0.0;
  for (int k = 0; k < 3; k++)
    r += o->h[k] * fabs(o->ax[k][0] * u[0] + o->ax[k][1] * u[1] + o->ax[k][2] * u[2]);
  return r;
}

/* A gap wider than grow between the boxes on the world's axes or on their faces' normals. */
static int obb_apart(const Obb* A, const Obb* B, double grow) {
  const double D[3] = {B->c[0] - A->c[0], B->c[1] - A->c[1], B->c[2] - A->c[2]};
  for (int a = 0; a < 3; a++) /* the world's axes first: the boxes' world extents */
    if (fabs(D[a]) - A->w[a] - B->w[a] > grow) return 1;
  for (int i = 0; i < 6; i++) {
    const double* u = i < 3 ? A->ax[i] : B->ax[i - 3];
    const double gap = fabs(D[0] * u[0] + D[1] * u[1] + D[2] * u[2])
                       - obb_reach(A, u) - obb_reach(B, u);
    if (gap > grow) return 1;
  }
  return 0;
}

/* Contacts are the model's only constraints: no equality, no joint or tendon limit, no
 * friction loss, no flex. Then a step without contacts has none at all (nefc = 0). */
static int only_contacts(const mjModel* m) {
  if (m->neq || m->nflex) return 0;
  for (int j = 0; j < m->njnt; j++) if (m->jnt_limited[j]) return 0;
  for (int t = 0; t < m->ntendon; t++)
    if (m->tendon_limited[t] || m->tendon_frictionloss[t] != 0.0) return 0;
  for (int i = 0; i < m->nv; i++) if (m->dof_frictionloss[i] != 0.0) return 0;
  return 1;
}

#define MAXG 64 /* geoms whose boxes may_touch keeps for the step (more: computed per pair) */

static int may_touch(const mjModel* m, const mjData* d, const Ctx* c) {
  if (c->npair < 0 || !c->primed) return 1;
  Obb box[MAXG], ga, gb;
  unsigned char have[MAXG];
  const int keep = m->ngeom <= MAXG;
  if (keep) memset(have, 0, sizeof(have));
  for (int i = 0; i < c->npair; i++) {
    const int g = c->pair[i][0], f = c->pair[i][1];
    const Obb *A, *B;
    if (keep) {
      if (!have[g]) { obb_of(m, d, g, &box[g]); have[g] = 1; }
      if (!have[f]) { obb_of(m, d, f, &box[f]); have[f] = 1; }
      A = &box[g];
      B = &box[f];
    } else {
      obb_of(m, d, g, &ga);
      obb_of(m, d, f, &gb);
      A = &ga;
      B = &gb;
    }
    const double grow = m->geom_margin[g] + m->geom_margin[f] + c->pad;
    if (!obb_apart(A, B, grow)) return 1;
  }
  return 0;
}

/* MuJoCo's own sparse product (exported, not in its public header): mj_fwdVelocity computes
 * the tendons' velocities with it. Weak: without it, end_velocity is never used. */
extern void mju_mulMatVecSparse(mjtNum* res, const mjtNum* mat, const mjtNum* vec, int nr,
                                const int* rownnz, const int* rowadr, const int* colind,
                                const int* rowsuper) __attribute__((weak));

/* The parts of mj_fwdVelocity that the step reads after mj_step2, in its order and by its own
 * functions: the tendons' velocities (the strut's damping), the bodies' velocities (cvel:
 * end_speeds) and the passive forces (qfrc_passive: the bookkeeping). The rest of it (the
 * actuators' velocities, the constraint references, qfrc_bias) is recomputed by the next
 * mj_step1 before anything reads it; the last step of a call, whose data the plant reads,
 * and a redone step's start run the whole mj_fwdVelocity. */
static void end_velocity(const mjModel* m, mjData* d) {
  mju_mulMatVecSparse(d->ten_velocity, d->ten_J, d->qvel, m->ntendon, m->ten_J_rownnz,
                      m->ten_J_rowadr, m->ten_J_colind, NULL);
  mj_comVel(m, d);
  mj_passive(m, d);
}

/* Once per context, at the end of a step: end_velocity's results against mj_fwdVelocity's,
 * bit for bit (1: the same, end_velocity may stand for it; -1: not); the data are left as
 * mj_fwdVelocity leaves them. */
#define CHK_BODY 64
#define CHK_TEN 16
static int check_end_velocity(const mjModel* m, mjData* d) {
  if (!mju_mulMatVecSparse || m->nflex || m->nbody > CHK_BODY || m->ntendon > CHK_TEN
      || m->nv > 64) {
    mj_fwdVelocity(m, d);
    return -1;
  }
  double cv[6 * CHK_BODY], qp[64], tv[CHK_TEN];
  end_velocity(m, d);
  memcpy(cv, d->cvel, sizeof(double) * 6 * m->nbody);
  memcpy(qp, d->qfrc_passive, sizeof(double) * m->nv);
  memcpy(tv, d->ten_velocity, sizeof(double) * m->ntendon);
  mj_fwdVelocity(m, d);
  const int same = !memcmp(cv, d->cvel, sizeof(double) * 6 * m->nbody)
                   && !memcmp(qp, d->qfrc_passive, sizeof(double) * m->nv)
                   && !memcmp(tv, d->ten_velocity, sizeof(double) * m->ntendon);
  return same ? 1 : -1;
}

int stairs_step(const mjModel* m, mjData* d, Ctx* c, const double* taus, int nsteps) {
  const int nv = m->nv;
  double qv[64], qv1[64], ws0[64], qp0[64], act0[64];
  if (nv > 64 || m->nq > 64 || m->na > 64) return -1;
  /* MuJoCo's profiling timers off while we step (the Python bindings install a clock as
   * mjcb_time: two clock reads per timed stage, ~4 % of a climb); they only fill
   * mjData.timer, never the dynamics. Restored before returning. */
  /* a step whose collision is skipped has no constraint at all (only_contacts): mj_step1 then
   * runs with constraints off too, nefc = 0 either way */
  const int no_other = only_contacts(m);
  mjfTime saved_time = mjcb_time;
  mjcb_time = 0;
  for (int s = 0; s < nsteps; s++) {
    const double dt = m->opt.timestep;
    cheap_trn(m, c, 1);
    {
      /* MuJoCo's energy (mjData.energy, read only after a call: the plant's energy terms)
       * computed in the last step's mj_step1 alone, where it is read from; contacts off when
       * none can touch (may_touch). The model's flags are restored at once. */
      mjModel* mm = (mjModel*)m;
      const int dflags = mm->opt.disableflags, eflags = mm->opt.enableflags;
      if (s < nsteps - 1) mm->opt.enableflags = eflags & ~mjENBL_ENERGY;
      if (!may_touch(m, d, c))
        mm->opt.disableflags = dflags | mjDSBL_CONTACT | (no_other ? mjDSBL_CONSTRAINT : 0);
      mj_step1(m, d);
      mm->opt.disableflags = dflags;
      mm->opt.enableflags = eflags;
    }
    c->primed = 1;
    memcpy(qv, d->qvel, sizeof(double) * nv);
    const double ox = d->subtree_com[3 * c->root], oz = d->subtree_com[3 * c->root + 2];
    const double oy = d->subtree_com[3 * c->root + 1];
    Rec recs[MAXW * SLOTS];
    int nrec = 0;
    int used[4 * MAXW * SLOTS], nused = 0;
    for (int wi = 0; wi < c->nw; wi++) {
      const int b = c->body[wi];
      const double cx = d->xpos[3 * b], cz = d->xpos[3 * b + 2];
      const double* cv = d->cvel + 6 * b;
      const double om = cv[1];
      const Law* L = law_of(c, wi);
      const Feat* F = (c->three_d && c->side[wi]) ? &c->feat2 : &c->feat;
      double vcx, vcz, cy = 0.0;
      if (c->three_d) { /* the lateral lever arms, as Robot3DPlant._step_python */
        const double wx = cv[0], wz = cv[2];
        cy = d->xpos[3 * b + 1];
        vcx = cv[3] + om * (cz - oz) - wz * (cy - oy);
        vcz = cv[5] + wx * (cy - oy) - om * (cx - ox);
      } else {
        vcx = cv[3] + om * (cz - oz);
        vcz = cv[5] - om * (cx - ox);
      }
      Con cons[8];
      int nc = contacts(F, c->r, cx, cz, cons, 8);
      if (s == nsteps - 1) {
        /* MultibodyWheels._wheel_penetration_energy at this axle position (mjData.xpos keeps
         * it after the step): every contact, in order, before the slots are chosen */
        double* W = c->w[wi];
        double pen = 0.0;
        for (int k = 0; k < nc; k++)
          pen += c->k_c * pow(cons[k].g, c->n_exp + 1.0) / (c->n_exp + 1.0);
        W[11] = cx;
        W[12] = cz;
        W[13] = nc < 8 ? pen : -1.0; /* (a full list may have been cut short) */
      }
      if (nc > SLOTS) { /* keep the deepest SLOTS, stable (as Python's sorted) */
        Con sel[SLOTS];
        int taken[8] = {0};
        for (int k = 0; k < SLOTS; k++) {
          int best = -1;
          for (int j = 0; j < nc; j++)
            if (!taken[j] && (best < 0 || cons[j].g > cons[best].g)) best = j;
          taken[best] = 1;
          sel[k] = cons[best];
        }
        for (int k = 0; k < SLOTS; k++) cons[k] = sel[k];
        nc = SLOTS;
      }
      const double* R = d->xmat + 9 * b;
      for (int k = 0; k < nc; k++) {
        const double g = cons[k].g, nx = cons[k].nx, nz = cons[k].nz;
        const double px = cons[k].px, pz = cons[k].pz;
        const double tx = nz, tz = -nx;
        const double ex = pz - cz, ez = cx - px;
        const double vpx = vcx + om * ex, vpz = vcz + om * ez;
        const double vt = tx * vpx + tz * vpz;
        const double vn = nx * vpx + nz * vpz;
        double coeff;
        if (g >= c->d_max) {
          coeff = c->c_max;
        } else {
          double u = g / c->d_max;
          coeff = c->c_max * u * u * (3.0 - 2.0 * u);
        }
        const double gn = pow(g, c->n_exp);
        double n0 = c->k_c * gn - coeff * vn;
        if (n0 <= 0.0) { n0 = 0.0; coeff = 0.0; }
        const int ta = c->tact[wi][k], na = c->nact[wi][k];
        use_site(m, c, wi, k);
        used[nused++] = ta;
        used[nused++] = na;
        Rec* q = recs + nrec++;
        q->wi = wi; q->ta = ta; q->na = na;
        q->tx = tx; q->tz = tz; q->nx = nx; q->nz = nz; q->ex = ex; q->ez = ez;
        q->vt = vt; q->vn = vn; q->n0 = n0; q->coeff = coeff;
        linearise(m, d, L, q, vt, 1);
        d->actuator_velocity[ta] = vt;
        mjtNum* gt = m->actuator_gear + 6 * ta;
        gt[0] = R[0] * tx + R[6] * tz;
        gt[1] = R[1] * tx + R[7] * tz;
        gt[2] = R[2] * tx + R[8] * tz;
        m->actuator_biasprm[na * mjNBIAS + 2] = -coeff;
        d->ctrl[na] = n0 + coeff * vn;
        d->actuator_velocity[na] = vn;
        mjtNum* gnn = m->actuator_gear + 6 * na;
        gnn[0] = R[0] * nx + R[6] * nz;
        gnn[1] = R[1] * nx + R[7] * nz;
        gnn[2] = R[2] * nx + R[8] * nz;
        const int st = c->site[wi][k];
        d->site_xpos[3 * st] = px;
        d->site_xpos[3 * st + 1] = cy;
        d->site_xpos[3 * st + 2] = pz;
      }
    }
    for (int i = 0; i < c->nused; i++) {
      int a = c->used[i], still = 0;
      for (int j = 0; j < nused; j++) if (used[j] == a) { still = 1; break; }
      if (!still) { m->actuator_biasprm[a * mjNBIAS + 2] = 0.0; d->ctrl[a] = 0.0; }
    }
    memcpy(c->used, used, sizeof(int) * nused);
    c->nused = nused;
    for (int wi = 0; wi < c->nw; wi++) d->ctrl[c->motor[wi]] = taus[wi];
    double stop_q = 0.0, stop2_q = 0.0;
    if (c->stop_act >= 0) stop_q = set_stop(m, d, c, c->stop_act, c->stop_qadr, c->stop_b);
    if (c->three_d && c->stop2_act >= 0)
      stop2_q = set_stop(m, d, c, c->stop2_act, c->stop2_qadr, c->stop2_b);
    mj_transmission(m, d);
    const double t0 = d->time;
    if (c->max_iter > 1) {
      memcpy(qp0, d->qpos, sizeof(double) * m->nq);
      memcpy(ws0, d->qacc_warmstart, sizeof(double) * nv);
      if (m->na) memcpy(act0, d->act, sizeof(double) * m->na);
    }
    for (int it = 1;; it++) {
      mj_step2(m, d);
      if (s == nsteps - 1 || c->vel_mode < 0) mj_fwdVelocity(m, d);
      else if (c->vel_mode > 0) end_velocity(m, d);
      else c->vel_mode = check_end_velocity(m, d);
      const double worst = end_speeds(d, c, recs, nrec, ox, oy, oz);
      if (worst <= c->tol) break;
      if (it >= c->max_iter) {
        c->redo[1] += 1.0;
        break;
      }
      if (it == 1) c->redo[0] += 1.0;
      /* redo the step from its start, each contact linearised at its end slip speed (at 0
         if the slip reversed, half-way from the last point from the fourth solve on); the
         last solve allowed with the friction at that point alone (bounded by mu_s N) */
      memcpy(d->qpos, qp0, sizeof(double) * m->nq);
      memcpy(d->qvel, qv, sizeof(double) * nv);
      memcpy(d->qacc_warmstart, ws0, sizeof(double) * nv);
      if (m->na) memcpy(d->act, act0, sizeof(double) * m->na);
      d->time = t0;
      mj_fwdVelocity(m, d);
      for (int i = 0; i < nrec; i++) {
        Rec* q = recs + i;
        double vl = q->vt1;
        if (q->vl * q->vt1 < 0.0) vl = 0.0; /* the slip reversed: try sticking */
        else if (it >= 3) vl = 0.5 * (q->vl + q->vt1); /* slow or circling: relax */
        linearise(m, d, law_of(c, q->wi), q, vl, it + 1 < c->max_iter);
        d->actuator_velocity[q->ta] = q->vt;
        d->actuator_velocity[q->na] = q->vn;
      }
    }
    memcpy(qv1, d->qvel, sizeof(double) * nv);
    const double hdt = 0.5 * dt;
    double motor = 0.0, passive = 0.0;
    for (int i = 0; i < nv; i++) passive += d->qfrc_passive[i] * (qv[i] + qv1[i]);
    passive = hdt * passive;
    for (int wi = 0; wi < c->nw; wi++) {
      double* W = c->w[wi];
      const double w0 = qv[c->dof[wi]], w1 = qv1[c->dof[wi]];
      const double pw = taus[wi] * (w0 + w1) * hdt;
      W[3] += pw;
      W[4] += fabs(pw);
      motor += pw;
      W[7] = 0.0; W[8] = 0.0; W[6] = 0.0; W[9] = 0.0; W[10] = -1.0;
    }
    double tang = 0.0, normal = 0.0, yaw = 0.0;
    for (int i = 0; i < nrec; i++) {
      const Rec* q = recs + i;
      double* W = c->w[q->wi];
      const double vt1 = q->vt1, vn1 = q->vn1;
      const double ft = q->ft0 + q->b2 * (vt1 - q->vl);
      const double fn = q->n0 - q->coeff * (vn1 - q->vn);
      const double dtt = -ft * (q->vt + vt1) * hdt;
      const double dnn = -fn * (q->vn + vn1) * hdt;
      tang += dtt;
      normal += dnn;
      if (c->three_d)
        yaw -= (d->xpos[3 * c->body[q->wi] + 1] - oy) * (ft * q->tx + fn * q->nx);
      W[2] += dtt + dnn;
      W[7] += q->n0; /* the N the friction law used */
      W[8] += ft;
      if (q->n0 > 0.0) { /* the smallest slip speed over the wheel's pushing contacts */
        const double a = vt1 < 0.0 ? -vt1 : vt1;
        if (W[10] < 0.0 || a < W[10]) W[10] = a;
      }
      W[9] = 1.0;
      if (q->n0 > W[6]) { W[6] = q->n0; W[5] = -vt1; }
    }
    for (int wi = 0; wi < c->nw; wi++) {
      double* W = c->w[wi];
      if (W[10] < 0.0) W[10] = 0.0;
      if (W[9] != 0.0) {
        const double a = W[5] >= 0.0 ? W[5] : -W[5];
        W[0] += a * dt;
        if (a > law_of(c, wi)->v_s) W[1] += a * dt;
      } else {
        W[5] = 0.0;
      }
    }
    double post = 0.0;
    if (c->three_d) { /* as Robot3DPlant._post_step, both stops */
      const int acts[2] = {c->stop_act, c->stop2_act}, dofs[2] = {c->stop_dof, c->stop2_dof};
      const double* bs[2] = {c->stop_b, c->stop2_b};
      const double qs[2] = {stop_q, stop2_q};
      for (int k = 0; k < 2; k++) {
        if (acts[k] < 0 || bs[k][1] == 0.0) continue;
        const int i = dofs[k];
        const double f = bs[k][0] + bs[k][1] * qs[k] + bs[k][2] * qv1[i];
        post -= f * (qv[i] + qv1[i]) * hdt;
      }
      c->yaw[0] = yaw;
      c->yaw[1] += yaw * dt;
      if (fabs(yaw) > c->yaw[2]) c->yaw[2] = fabs(yaw);
    } else if (c->stop_act >= 0 && c->stop_b[1] != 0.0) {
      const int i = c->stop_dof;
      const double f = c->stop_b[0] + c->stop_b[1] * stop_q + c->stop_b[2] * qv1[i];
      post = -f * (qv[i] + qv1[i]) * hdt;
    }
    double cons = 0.0;
    for (int i = 0; i < nv; i++) cons += d->qfrc_constraint[i] * (qv[i] + qv1[i]);
    c->acc[0] += motor;
    c->acc[1] -= passive;
    c->acc[4] += post;
    c->acc[2] += tang;
    c->acc[3] += normal;
    c->acc[4] -= hdt * cons;
  }
  cheap_trn(m, c, 0);
  mjcb_time = saved_time;
  /* what MultibodyWheels._step_n judges after the steps: MuJoCo's divergence warnings or a
   * non-finite state (1: unstable; the caller raises) */
  if (d->warning[mjWARN_BADQACC].number || d->warning[mjWARN_BADQPOS].number
      || d->warning[mjWARN_BADQVEL].number || !isfinite(d->qpos[0] + d->qvel[0] + d->time))
    return 1;
  return 0;
}

/* RobotPlant._settle: nsteps steps, each with every wheel's torque gain * its joint velocity
 * at the step's start (the wheels braked); stairs_step's return value of the last step. */
int stairs_settle(const mjModel* m, mjData* d, Ctx* c, double gain, int nsteps) {
  double taus[MAXW];
  int rc = 0;
  for (int s = 0; s < nsteps; s++) {
    for (int i = 0; i < c->nw; i++) taus[i] = gain * d->qvel[c->dof[i]];
    rc = stairs_step(m, d, c, taus, 1);
    if (rc < 0) return rc;
  }
  return rc;
}

int ctx_size(void) { return (int)sizeof(Ctx); }
