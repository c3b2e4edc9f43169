/* A Cyclone DDS participant (Debian's libddsc, C, with its DDS Security plugins) that joins a
 * local qvec-arms run as a ROS 2 node with SROS2 would: it subscribes to the run's sim_state
 * with the ROS 2 type name, decodes each sample with idlc's code for msgs/msg/SimState.msg, and
 * prints one JSON line with what it got:
 *   {"sim_states": N, "first": [EPISODE, STEP], "last": [EPISODE, STEP], "other_run_states": M,
 *    "participants_seen": K, "guid_prefix": "HEX", "seconds": T, "secure": true|false}
 * first and last are the first and last state of run R it decoded (so that a caller can check
 * it got every state in between); participants_seen counts the other participants Cyclone
 * reported on its DCPSParticipant builtin topic; guid_prefix is its own participant's, as
 * RustDDS's logs print a remote participant's.
 *
 *   secure_peer --domain-id D --run-id R [--namespace /qvec] [--enclave DIR] [--want N]
 *               [--seconds S] [--trace FILE]
 *
 * --enclave DIR: an SROS2 enclave (identity_ca.cert.pem, cert.pem, key.pem,
 * permissions_ca.cert.pem, governance.p7s, permissions.p7s, as launch_scripts/keystore.sh
 * writes them); without it the participant has no DDS Security. It stops at N states of run R,
 * at S seconds, or at SIGTERM. --trace FILE writes Cyclone's trace (discovery and security
 * categories included), where a refused handshake shows. Discovery is loopback only, unicast to
 * 127.0.0.1's participant ports, as the nodes' default (docs/nodes.md, "Discovery").
 * Exit status: 0 once it reported, 2 if the participant could not be created (bad enclave). */
#define _POSIX_C_SOURCE 200809L
#include <dds/dds.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "qvec_msgs.h"

#ifndef SECURITY_PLUGINS
#define SECURITY_PLUGINS "/usr/lib/x86_64-linux-gnu/libddsc0debian"
#endif

static volatile sig_atomic_t stop = 0;
static void on_term(int sig) { (void)sig; stop = 1; }

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(const char *why) {
  fprintf(stderr, "secure_peer: %s\nusage: secure_peer --domain-id D --run-id R [--namespace /qvec] [--enclave DIR] [--want N] [--seconds S] [--trace FILE]\n", why);
  exit(64);
}

static int readable(const char *dir, const char *file) {
  char p[4096];
  snprintf(p, sizeof p, "%s/%s", dir, file);
  if (access(p, R_OK) == 0) return 1;
  fprintf(stderr, "secure_peer: --enclave %s: no readable %s\n", dir, file);
  return 0;
}

int main(int argc, char **argv) {
  long domain = -1, want = 20;
  double seconds = 60.0;
  const char *run_id = NULL, *ns = "/qvec", *enclave = NULL, *trace = NULL;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    if (i + 1 >= argc) usage("every option takes a value");
    const char *v = argv[++i];
    char *end = NULL;
    if (!strcmp(a, "--domain-id")) { domain = strtol(v, &end, 10); if (*end || domain < 0 || domain > 232) usage("--domain-id: expected 0-232"); }
    else if (!strcmp(a, "--run-id")) run_id = v;
    else if (!strcmp(a, "--namespace")) ns = v;
    else if (!strcmp(a, "--enclave")) enclave = v;
    else if (!strcmp(a, "--want")) { want = strtol(v, &end, 10); if (*end || want < 0) usage("--want: expected a count"); }
    else if (!strcmp(a, "--seconds")) { seconds = strtod(v, &end); if (*end || !(seconds > 0)) usage("--seconds: expected a positive number"); }
    else if (!strcmp(a, "--trace")) trace = v;
    else { fprintf(stderr, "secure_peer: unknown option %s\n", a); usage("see above"); }
  }
  if (domain < 0 || !run_id) usage("--domain-id and --run-id are required");
  if (enclave) {
    const char *files[] = {"identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"};
    for (size_t k = 0; k < sizeof files / sizeof *files; k++)
      if (!readable(enclave, files[k])) return 2;
  }

  signal(SIGTERM, on_term);
  signal(SIGINT, on_term);
  static char xml[16384];
  int n = snprintf(xml, sizeof xml,
      "<CycloneDDS><Domain Id=\"any\">"
      "<General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces><AllowMulticast>false</AllowMulticast></General>"
      "<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>"
      "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery>");
  if (trace)
    n += snprintf(xml + n, sizeof xml - n,
        "<Tracing><Category>config,discovery,info,warning,error</Category><OutputFile>%s</OutputFile></Tracing>", trace);
  if (enclave)
    n += snprintf(xml + n, sizeof xml - n,
        "<Security>"
        "<Authentication><Library path=\"%s/libdds_security_auth.so\" initFunction=\"init_authentication\" finalizeFunction=\"finalize_authentication\"/>"
        "<IdentityCA>file:%s/identity_ca.cert.pem</IdentityCA><IdentityCertificate>file:%s/cert.pem</IdentityCertificate>"
        "<PrivateKey>file:%s/key.pem</PrivateKey></Authentication>"
        "<AccessControl><Library path=\"%s/libdds_security_ac.so\" initFunction=\"init_access_control\" finalizeFunction=\"finalize_access_control\"/>"
        "<PermissionsCA>file:%s/permissions_ca.cert.pem</PermissionsCA><Governance>file:%s/governance.p7s</Governance>"
        "<Permissions>file:%s/permissions.p7s</Permissions></AccessControl>"
        "<Cryptographic><Library path=\"%s/libdds_security_crypto.so\" initFunction=\"init_crypto\" finalizeFunction=\"finalize_crypto\"/></Cryptographic>"
        "</Security>",
        SECURITY_PLUGINS, enclave, enclave, enclave, SECURITY_PLUGINS, enclave, enclave, enclave, SECURITY_PLUGINS);
  n += snprintf(xml + n, sizeof xml - n, "</Domain></CycloneDDS>");
  if (n >= (int)sizeof xml) { fprintf(stderr, "secure_peer: configuration too long\n"); return 2; }

  dds_entity_t dom = dds_create_domain((dds_domainid_t)domain, xml);
  if (dom < 0) { fprintf(stderr, "secure_peer: cannot create domain %ld: %s\n", domain, dds_strretcode(dom)); return 2; }
  dds_entity_t dp = dds_create_participant((dds_domainid_t)domain, NULL, NULL);
  if (dp < 0) { fprintf(stderr, "secure_peer: cannot create the participant on domain %ld: %s\n", domain, dds_strretcode(dp)); return 2; }
  dds_guid_t own;
  dds_get_guid(dp, &own);

  char topic_name[512];
  snprintf(topic_name, sizeof topic_name, "rt%s/sim_state", strcmp(ns, "/") ? ns : "");
  dds_entity_t topic = dds_create_topic(dp, &qvec_msgs_msg_dds__SimState__desc, topic_name, NULL, NULL);
  if (topic < 0) { fprintf(stderr, "secure_peer: cannot create topic %s: %s\n", topic_name, dds_strretcode(topic)); return 2; }
  /* The run's QoS (nodes/dds/src/dds.rs qos): Reliable, KeepLast, Volatile. */
  dds_qos_t *qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_MSECS(100));
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 64);
  dds_qset_durability(qos, DDS_DURABILITY_VOLATILE);
  dds_entity_t states = dds_create_reader(dp, topic, qos, NULL);
  dds_delete_qos(qos);
  if (states < 0) { fprintf(stderr, "secure_peer: cannot subscribe to %s: %s\n", topic_name, dds_strretcode(states)); return 2; }
  dds_entity_t parts = dds_create_reader(dp, DDS_BUILTIN_TOPIC_DCPSPARTICIPANT, NULL, NULL);

  fprintf(stderr, "secure_peer: subscribed to %s on domain %ld\n", topic_name, domain);
  enum { MAXS = 32, MAXP = 256 };
  void *samples[MAXS] = {0};
  dds_sample_info_t infos[MAXS];
  dds_guid_t seen[MAXP];
  long n_states = 0, n_seen = 0, other_runs = 0;
  int matched = 0;
  unsigned long long first_e = 0, first_s = 0, last_e = 0, last_s = 0;
  double t0 = now_s();
  while (!stop && n_states < want && now_s() - t0 < seconds) {
    int got = dds_take(states, samples, infos, MAXS, MAXS);
    for (int k = 0; k < got; k++) {
      if (!infos[k].valid_data) continue;
      const qvec_msgs_msg_dds__SimState_ *s = samples[k];
      if (s->run_id && !strcmp(s->run_id, run_id)) {
        if (n_states++ == 0) { first_e = s->episode; first_s = s->step; }
        last_e = s->episode; last_s = s->step;
      } else other_runs++;
    }
    if (got > 0) dds_return_loan(states, samples, got);
    /* Said once, so that a test can start the run only when this reader is matched (a secured
       match comes after the handshakes and the crypto tokens). */
    if (!matched) {
      dds_subscription_matched_status_t ms;
      if (dds_get_subscription_matched_status(states, &ms) == DDS_RETCODE_OK && ms.current_count > 0) {
        matched = 1;
        fprintf(stderr, "secure_peer: matched a writer of %s\n", topic_name);
        fflush(stderr);
      }
    }
    void *ps[MAXS] = {0};
    dds_sample_info_t pi[MAXS];
    int gp = dds_take(parts, ps, pi, MAXS, MAXS);
    for (int k = 0; k < gp; k++) {
      if (!pi[k].valid_data) continue;
      const dds_builtintopic_participant_t *p = ps[k];
      if (!memcmp(&p->key, &own, sizeof own)) continue;
      int known = 0;
      for (long j = 0; j < n_seen; j++) known |= !memcmp(&seen[j], &p->key, sizeof own);
      if (!known && n_seen < MAXP) seen[n_seen++] = p->key;
    }
    if (gp > 0) dds_return_loan(parts, ps, gp);
    if (got <= 0) {
      struct timespec d = {0, 5 * 1000 * 1000};
      nanosleep(&d, NULL);
    }
  }
  char prefix[25];
  for (int k = 0; k < 12; k++) snprintf(prefix + 2 * k, 3, "%02x", own.v[k]);
  printf("{\"sim_states\": %ld, \"first\": [%llu, %llu], \"last\": [%llu, %llu], \"other_run_states\": %ld, "
         "\"participants_seen\": %ld, \"guid_prefix\": \"%s\", \"seconds\": %.2f, \"secure\": %s}\n",
         n_states, first_e, first_s, last_e, last_s, other_runs, n_seen, prefix, now_s() - t0, enclave ? "true" : "false");
  fflush(stdout);
  dds_delete(dp);
  dds_delete(dom);
  return 0;
}
