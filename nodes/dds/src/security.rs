//! DDS Security for a node: the enclave's files checked before the participant is built, and
//! the participant built with RustDDS's DDS Security 1.1 built-in plugins (PKI-DH
//! authentication, signed permissions and governance, AES-GCM protection) from them.
//!
//! Which keystore and enclave: [`qvec_msgs::security`] (ROS 2's variables). The keystore:
//! `launch_scripts/keystore.sh` (SROS2 layout), documented in docs/security.md.
//!
//! Why check the files here when RustDDS checks them again: RustDDS's errors at participant
//! creation name neither the file nor the enclave ("certificate verification failed"), and a
//! participant whose permissions name another subject starts and then simply never matches
//! anyone, which looks like a hang. The checks below stop a node at start with the file at
//! fault: a missing or unreadable file, a certificate from another identity CA, a key that is
//! not the certificate's, an expired certificate, a governance or permissions document not
//! signed by the permissions CA, permissions without a grant for the certificate's subject.

pub use qvec_msgs::security::{default_enclave, Enclave, Keystore, ENCLAVE_FILES};

#[cfg(feature = "security")]
mod checks {
    use super::Enclave;
    use anyhow::{anyhow, bail, Context, Result};
    use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
    use openssl::stack::Stack;
    use openssl::x509::{store::X509StoreBuilder, X509};
    use std::path::{Path, PathBuf};

    fn read(e: &Enclave, file: &str) -> Result<(PathBuf, Vec<u8>)> {
        let p = e.dir.join(file);
        let bytes = std::fs::read(&p).with_context(|| {
            format!(
                "enclave {} cannot be used: cannot read {} (an enclave holds {}; launch_scripts/keystore.sh makes them)",
                e.name,
                p.display(),
                super::ENCLAVE_FILES.join(", ")
            )
        })?;
        Ok((p, bytes))
    }

    fn cert(e: &Enclave, file: &str) -> Result<(PathBuf, X509)> {
        let (p, bytes) = read(e, file)?;
        let c = X509::from_pem(&bytes).map_err(|err| anyhow!("{} is not a PEM X.509 certificate: {err}", p.display()))?;
        Ok((p, c))
    }

    fn subject(c: &X509) -> String {
        c.subject_name()
            .entries()
            .map(|en| format!("{}={}", en.object().nid().short_name().unwrap_or("?"), en.data().to_string().unwrap_or_default()))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// An S/MIME document signed by exactly `ca` (DDS Security: the permissions CA signs
    /// governance and permissions); its signed text.
    fn signed_text(path: &Path, bytes: &[u8], ca: &X509, ca_path: &Path) -> Result<Vec<u8>> {
        let (p7, content) =
            Pkcs7::from_smime(bytes).map_err(|err| anyhow!("{} is not an S/MIME signed document: {err}", path.display()))?;
        let mut certs = Stack::new()?;
        certs.push(ca.clone())?;
        let store = X509StoreBuilder::new()?.build();
        let mut out = Vec::new();
        // NOINTERN: the signer must be the given CA certificate, not one the document carries;
        // NOVERIFY: no chain to build (the CA is the trust anchor itself).
        p7.verify(&certs, &store, content.as_deref(), Some(&mut out), Pkcs7Flags::NOINTERN | Pkcs7Flags::NOVERIFY).map_err(|_| {
            anyhow!("{} is not signed by the permissions CA in {} (signed by another CA, or altered)", path.display(), ca_path.display())
        })?;
        Ok(out)
    }

    pub fn check(e: &Enclave) -> Result<()> {
        if !e.dir.is_dir() {
            bail!("enclave {} not found: {} is not a folder (launch_scripts/keystore.sh makes one per node role)", e.name, e.dir.display());
        }
        let (id_ca_path, id_ca) = cert(e, "identity_ca.cert.pem")?;
        let (cert_path, c) = cert(e, "cert.pem")?;
        let ca_key = id_ca.public_key()?;
        let ok = c.verify(&ca_key).unwrap_or(false);
        if !ok {
            bail!(
                "{} is not signed by the identity CA in {}: the certificate (subject {}) comes from another CA; make the enclave \
                 with this keystore's CA",
                cert_path.display(),
                id_ca_path.display(),
                subject(&c)
            );
        }
        let now = openssl::asn1::Asn1Time::days_from_now(0)?;
        if c.not_after() < now {
            bail!("{} expired on {}; make the enclave again", cert_path.display(), c.not_after());
        }
        if c.not_before() > now {
            bail!("{} is valid only from {} (is this host's clock right?)", cert_path.display(), c.not_before());
        }
        let (key_path, key_bytes) = read(e, "key.pem")?;
        let key = openssl::pkey::PKey::private_key_from_pem(&key_bytes).map_err(|err| {
            anyhow!("{} is not an unencrypted PEM private key (RustDDS reads no password-protected key): {err}", key_path.display())
        })?;
        if !c.public_key()?.public_eq(&key) {
            bail!("{} is not the private key of {}", key_path.display(), cert_path.display());
        }
        let (perm_ca_path, perm_ca) = cert(e, "permissions_ca.cert.pem")?;
        let (gov_path, gov) = read(e, "governance.p7s")?;
        signed_text(&gov_path, &gov, &perm_ca, &perm_ca_path)?;
        let (perm_path, perm) = read(e, "permissions.p7s")?;
        let text = signed_text(&perm_path, &perm, &perm_ca, &perm_ca_path)?;
        // A grant must name the certificate's subject, or the node would start and match no
        // one. SROS2 writes the subject as "CN=<enclave>"; compare the CN values.
        let cn = c
            .subject_name()
            .entries_by_nid(openssl::nid::Nid::COMMONNAME)
            .next()
            .and_then(|en| en.data().to_string().ok())
            .unwrap_or_default();
        let text = String::from_utf8_lossy(&text);
        let granted = text.split("<subject_name>").skip(1).filter_map(|s| s.split("</subject_name>").next()).any(|s| {
            s.split(',').any(|rdn| rdn.trim().strip_prefix("CN=").is_some_and(|v| v.trim() == cn))
        });
        if !granted {
            bail!("{} has no grant for the subject CN={cn} of {}", perm_path.display(), cert_path.display());
        }
        Ok(())
    }
}

/// Add DDS Security from enclave `e` to a participant builder, once its files pass the checks
/// of the module's comment (the error names the file at fault). A build without the `security`
/// feature refuses every enclave.
pub fn secure(
    builder: ros2_client::dds::rustdds::DomainParticipantBuilder,
    e: &Enclave,
) -> anyhow::Result<ros2_client::dds::rustdds::DomainParticipantBuilder> {
    #[cfg(feature = "security")]
    {
        use ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles;
        checks::check(e)?;
        // The participant key is unencrypted (RustDDS cannot decrypt one), hence no password.
        Ok(builder.builtin_security(DomainParticipantSecurityConfigFiles::with_ros_default_names(&e.dir, String::new())))
    }
    #[cfg(not(feature = "security"))]
    {
        let _ = builder;
        anyhow::bail!("enclave {}: this build has no DDS Security (build qvec-nodes with its `security` feature, the default)", e.name)
    }
}
