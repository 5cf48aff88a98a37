/* The run's summary and JSON: see board_report.h. */
#define _POSIX_C_SOURCE 200809L
#include "board_report.h"
#include "link_board.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include <stewart/stewart_params.h>

void board_report_transitions(void *ctx)
{
    board_report *r = ctx;
    const supervisor *sv = &r->app->sv;
    const uint32_t n = __atomic_load_n(&sv->log_count, __ATOMIC_ACQUIRE);
    for (; r->printed < n; ++r->printed) {
        const sv_log_entry *e = &sv->log[r->printed];
        if (!r->quiet)
            printf("[%9.3f s] %s -> %s (%s%s%s)\n", (double)e->period / r->app->rate_hz,
                   sv_state_name(e->from), sv_state_name(e->to), sv_event_name(e->event),
                   e->reason[0] ? ": " : "", e->reason);
    }
    if (!r->quiet) fflush(stdout);
}

static void json_str(FILE *fh, const char *s)
{
    fputc('"', fh);
    for (; s && *s; ++s) {
        if (*s == '"' || *s == '\\') fprintf(fh, "\\%c", *s);
        else if ((unsigned char)*s < 0x20) fprintf(fh, "\\u%04x", (unsigned)(unsigned char)*s);
        else fputc(*s, fh);
    }
    fputc('"', fh);
}

static void json_num(FILE *fh, double v)
{
    if (isfinite(v)) fprintf(fh, "%.17g", v); else fputs("null", fh);
}

static void key_str(FILE *fh, const char *key, const char *v)
{
    fprintf(fh, "  \"%s\": ", key);
    if (v) json_str(fh, v); else fputs("null", fh);
    fputs(",\n", fh);
}

static double us(double ns) { return ns * 1e-3; }

int board_report_print(const board_report *r)
{
    const board_app *a = r->app;
    const metrics *m = a->metrics;
    const rt_stats *t = r->rt;
    const supervisor *sv = &a->sv;
    if (m && m->n) {
        printf("metrics: %ld samples (%.2f s)", m->n, m->t_last - m->t_first);
        if (m->have_truth)
            printf("; e_t final %.5f RMS %.5f; e_l final %.5f RMS %.5f", m->e_t,
                   sqrt(m->sum_et2 / (double)m->n), m->e_l, sqrt(m->sum_el2 / (double)m->n));
        printf("; peak |F| %.3f N", m->peak_force);
        if (m->driven)
            printf("; peak |duty| %.3f, at +-1 for %.2f s", m->peak_duty,
                   (double)m->duty_saturated * m->dt);
        printf("\n");
    }
    const double n = t->periods > 0 ? (double)t->periods : 1.0;
    printf("timing: %lld periods at %g Hz%s, %lld deadline misses (%lld periods skipped)",
           (long long)t->periods, t->rate_hz, t->free_run ? " (free run)" : "",
           (long long)t->misses, (long long)t->skipped);
    if (!t->free_run)
        printf(", latency max %.1f us mean %.1f us p99 %.0f us", us((double)t->latency_max_ns),
               us(t->latency_sum_ns) / n, rt_latency_percentile(t, 99.0));
    printf(", work max %.1f us mean %.1f us; SCHED_FIFO %s, memory %s\n",
           us((double)t->work_max_ns), us(t->work_sum_ns) / n,
           t->realtime_granted ? "granted" : "not used", t->memory_locked ? "locked" : "not locked");
    printf("exit: %s", sv_state_name(sv->state));
    if (sv->state == SV_FAULT)
        printf(" (%s at t = %.3f s: %s)", sv_source_name(sv->fault),
               (double)sv->fault_period / a->rate_hz, sv->fault_detail);
    else if (a->stop_reason[0])
        printf(" (%s)", a->stop_reason);
    if (r->have_sim) printf(", outputs %s", r->sim.zero ? "at zero" : "NOT AT ZERO");
    printf(", exit code %d", r->exit_code);
    if (r->log_file) printf("; log %s (%ld rows, %ld dropped)", r->log_file, a->logged, a->dropped);
    if (r->json_file) printf("; metrics %s", r->json_file);
    printf("\n");
    return 0;
}

static void timing_json(FILE *fh, const rt_stats *t)
{
    const double n = t->periods > 0 ? (double)t->periods : 1.0;
    fprintf(fh, "  \"timing\": {\"rate_hz\": %.17g, \"free_run\": %s, \"realtime\": %s, "
            "\"priority\": %d, \"memory_locked\": %s, \"periods\": %lld, \"deadline_misses\": "
            "%lld, \"periods_skipped\": %lld, \"wall_s\": %.17g,\n", t->rate_hz,
            t->free_run ? "true" : "false", t->realtime_granted ? "true" : "false", t->priority,
            t->memory_locked ? "true" : "false", (long long)t->periods, (long long)t->misses,
            (long long)t->skipped, t->wall_s);
    if (t->free_run) fputs("    \"latency_us\": null,\n", fh);
    else {
        fprintf(fh, "    \"latency_us\": {\"max\": %.17g, \"mean\": %.17g, \"p50\": %g, \"p99\": %g, "
                "\"p999\": %g, \"overflow_over_1000\": %u, \"histogram\": [",
                us((double)t->latency_max_ns), us(t->latency_sum_ns) / n,
                rt_latency_percentile(t, 50), rt_latency_percentile(t, 99),
                rt_latency_percentile(t, 99.9), t->hist[RT_HIST_BINS]);
        int first = 1;
        for (int i = 0; i < RT_HIST_BINS; ++i)
            if (t->hist[i]) { fprintf(fh, "%s[%d, %u]", first ? "" : ", ", i, t->hist[i]); first = 0; }
        fputs("]},\n", fh);
    }
    fprintf(fh, "    \"work_us\": {\"max\": %.17g, \"mean\": %.17g}},\n",
            us((double)t->work_max_ns), us(t->work_sum_ns) / n);
}

static void supervisor_json(FILE *fh, const board_app *a)
{
    const supervisor *sv = &a->sv;
    fprintf(fh, "  \"supervisor\": {\"final_state\": \"%s\", \"fault\": ", sv_state_name(sv->state));
    if (sv->state == SV_FAULT) {
        fprintf(fh, "{\"source\": \"%s\", \"period\": %lld, \"t\": %.17g, \"detail\": ",
                sv_source_name(sv->fault), (long long)sv->fault_period,
                (double)sv->fault_period / a->rate_hz);
        json_str(fh, sv->fault_detail);
        fputs("}", fh);
    } else fputs("null", fh);
    fputs(",\n    \"stop_reason\": ", fh);
    json_str(fh, a->stop_reason);
    fprintf(fh, ", \"transitions_lost\": %u,\n    \"transitions\": [", sv->log_lost);
    for (uint32_t i = 0; i < sv->log_count; ++i) {
        const sv_log_entry *e = &sv->log[i];
        fprintf(fh, "%s\n      {\"period\": %lld, \"t\": %.17g, \"from\": \"%s\", \"event\": \"%s\", "
                "\"to\": \"%s\", \"reason\": ", i ? "," : "", (long long)e->period,
                (double)e->period / a->rate_hz, sv_state_name(e->from), sv_event_name(e->event),
                sv_state_name(e->to));
        json_str(fh, e->reason);
        fputs("}", fh);
    }
    fputs("]},\n", fh);
}

/* The PC link's clock estimate and what it did with the PC's IMU samples. */
static void link_json(FILE *fh, const link_board *l)
{
    if (!l) { fputs("  \"link\": null,\n", fh); return; }
    int64_t offset = 0, bound = 0;
    /* at the chosen round trip's own time: its half round trip, no drift yet */
    const int synced = link_clock_estimate(&l->clock, 0, &offset, &bound) == LINK_OK;
    fputs("  \"link\": {\"clock_offset_us\": ", fh);
    if (synced) fprintf(fh, "%lld", (long long)offset); else fputs("null", fh);
    fputs(", \"clock_bound_us\": ", fh);
    if (synced) fprintf(fh, "%lld", (long long)bound); else fputs("null", fh);
    fprintf(fh, ", \"kernel_receipt_times\": %s, \"probes\": %u, \"probe_answers\": %u, "
            "\"probe_unmatched\": %u, \"imu_received\": %u, \"imu_refused\": {\"unsynced\": %u, "
            "\"future\": %u, \"old\": %u, \"reordered\": %u}, \"keyed\": %s, "
            "\"refused\": {\"bad\": %u, \"bad_mac\": %u, \"replay\": %u, \"unknown\": %u, "
            "\"no_key\": %u, \"dropped\": %u, \"stale\": %u}, \"hello_refused\": %u},\n",
            l->kernel_stamps ? "true" : "false", l->probes, l->probe_answers, l->probe_unmatched,
            l->imu_received, l->imu_unsynced, l->imu_future, l->imu_old, l->imu_reordered,
            l->key.set ? "true" : "false", l->rx_bad, l->rx_bad_mac, l->rx_replay, l->rx_unknown,
            l->rx_no_key, l->rx_dropped, l->rx_stale, l->hello_refused);
}

int board_report_json(const board_report *r, const char *path)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *fh = fopen(tmp, "w");
    if (!fh) return -1;
    const board_app *a = r->app;
    const rt_stats *t = r->rt;
    const int sim = r->have_sim;
    fputs("{\n", fh);
    key_str(fh, "program", "stewart_board");
    key_str(fh, "version", "stewart_board-4");
    key_str(fh, "params_sha256", STEWART_PARAMS_SHA256);
    key_str(fh, "scenario", a->sc->name);
    key_str(fh, "io", r->io_name);
    key_str(fh, "plant", sim ? (a->driven ? "generated model, P16 legs" : "generated model")
                             : "the platform");
    key_str(fh, "plant_params_sha256", sim ? STEWART_PARAMS_SHA256 : NULL);
    fputs("  \"faults\": [", fh);
    for (int i = 0; i < r->n_inject; ++i) { if (i) fputs(", ", fh); json_str(fh, r->inject_specs[i]); }
    fputs("],\n", fh);
    key_str(fh, "mode", "default");
    fprintf(fh, "  \"seed\": %llu,\n", r->seed);
    key_str(fh, "backend", sim ? "stewart_board, sim backend (generated C)" : "stewart_board");
    key_str(fh, "controller", "c");
    key_str(fh, "ekf_tuning", "physical");
    fputs("  \"feedforward\": true,\n  \"fl_at_true_state\": false,\n", fh);
    fprintf(fh, "  \"sensor_noise\": %s,\n", sim && r->noise_scale > 0 ? "true" : "false");
    fputs("  \"noise_scale\": ", fh); json_num(fh, sim ? r->noise_scale : NAN); fputs(",\n", fh);
    key_str(fh, "velocity_reference", "paper");
    fprintf(fh, "  \"sensor_std\": {\"leg_length_m\": %.17g, \"euler_angle_rad\": %.17g, "
            "\"body_rate_rad_s\": %.17g},\n", STEWART_LEG_LENGTH_STD, STEWART_EULER_ANGLE_STD,
            STEWART_BODY_RATE_STD);
    if (a->metrics) metrics_write_json(a->metrics, fh);
    key_str(fh, "actuators", r->actuators);
    key_str(fh, "drive", a->driven ? r->drive : NULL);
    fputs("  \"fk_init_iterations\": null,\n", fh);
    fprintf(fh, "  \"sim_wall_s\": %.17g,\n", t->wall_s);
    fputs("  \"realtime_factor\": ", fh);
    json_num(fh, t->wall_s > 0 && a->metrics ? (double)a->metrics->n * STEWART_SAMPLE_TIME / t->wall_s : NAN);
    fputs(",\n", fh);
    fprintf(fh, "  \"truth\": %s,\n  \"realtime\": %s,\n", sim ? "true" : "false",
            t->realtime_granted ? "true" : "false");
    if (sim) {
        fprintf(fh, "  \"noise\": {\"source\": \"%s\", \"file\": ",
                r->noise_file ? "file" : "xoshiro256** + Box-Muller");
        if (r->noise_file) json_str(fh, r->noise_file); else fputs("null", fh);
        fprintf(fh, ", \"rows_file\": %ld, \"rows_generated\": %ld},\n", r->sim.noise_rows_file,
                r->sim.noise_rows_generated);
    }
    timing_json(fh, t);
    supervisor_json(fh, a);
    int32_t late[12];
    if (stewart_controller_late_counters(&a->ctrl, late) != STEWART_OK) memset(late, 0, sizeof late);
    fprintf(fh, "  \"measurement_ages\": {\"legs_max\": %d, \"imu_max\": %d, \"late\": [",
            a->age_max[0], a->age_max[1]);
    for (int i = 0; i < 12; ++i) fprintf(fh, "%s%d", i ? ", " : "", (int)late[i]);
    fputs("]},\n", fh);
    link_json(fh, a->link);
    fputs("  \"log\": {\"file\": ", fh);
    if (r->log_file) json_str(fh, r->log_file); else fputs("null", fh);
    fprintf(fh, ", \"rows\": %ld, \"dropped\": %ld},\n", a->logged, a->dropped);
    if (sim) {
        const board_io_sim_record *s = &r->sim;
        fprintf(fh, "  \"outputs\": {\"zero_at_exit\": %s, \"last_nonzero_sample\": %ld, "
                "\"samples\": %ld, \"writes\": %ld, \"safes\": %ld, \"last_command\": [",
                s->zero ? "true" : "false", s->last_nonzero, s->samples, s->writes, s->safes);
        for (int i = 0; i < 6; ++i) {
            if (i) fputs(", ", fh);
            json_num(fh, s->driven ? s->duty[i] : s->force[i]);
        }
        fputs("]},\n", fh);
    }
    fprintf(fh, "  \"exit_code\": %d\n}\n", r->exit_code);
    if (fclose(fh) != 0) return -1;
    return rename(tmp, path) == 0 ? 0 : -1;
}
