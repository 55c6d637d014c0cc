apiVersion: apps/v1
kind: Deployment
metadata:
  name: recorder
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: recorder
          image: bikvil/recorder:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 100m, memory: 128Mi}
            limits: {memory: 256Mi}
          args: ["python", "-m", "bikvil_recorder"]
          env:
            - {name: BIKVIL_SERVICE, value: recorder}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tls/bikvil-router.bikvil.svc.cluster.local:7447"}
            # TLS with mutual authentication as recorder (Secret bikvil-certs-recorder, deploy/k8s/secrets.sh)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
            # rotation, readers' lag and retention (oldest first beyond 4 GiB or 7 days), as in compose
            - {name: BIKVIL_RECORD_MAX_MB, value: "512"}
            - {name: BIKVIL_RECORD_MAX_AGE_S, value: "3600"}
            - {name: BIKVIL_RECORD_FLUSH_S, value: "2"}
            - {name: BIKVIL_RECORD_KEEP_MB, value: "4096"}
            - {name: BIKVIL_RECORD_KEEP_AGE_S, value: "604800"}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
            - {name: data, mountPath: /data}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-recorder, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: data
          persistentVolumeClaim: {claimName: mcap}
